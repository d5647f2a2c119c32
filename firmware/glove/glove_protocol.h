/* Glove link protocol (docs/glove-protocol.md), portable C99: CRC-16, COBS, frames.
 *
 * Byte for byte the same codec as cathsense/devices/glove/protocol.py; the host test
 * tests/glove/test_firmware_codec.py compiles this file with gcc and checks both
 * against each other. No allocation, no I/O: the sketch feeds bytes and sends bytes.
 */
#ifndef GLOVE_PROTOCOL_H
#define GLOVE_PROTOCOL_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define GLOVE_VERSION_MAJOR 1
#define GLOVE_VERSION_MINOR 0
#define GLOVE_CHANNELS 6
#define GLOVE_MAX_FRAME 32   /* encoded, both 0x00 delimiters included */
#define GLOVE_HEADER 7       /* type u8, seq u16 LE, timestamp_us u32 LE */
#define GLOVE_CRC 2
#define GLOVE_MAX_PAYLOAD 18 /* COMMAND */
#define GLOVE_MAX_RAW (GLOVE_HEADER + GLOVE_MAX_PAYLOAD + GLOVE_CRC)
#define GLOVE_MAX_ENCODED (GLOVE_MAX_FRAME - 2) /* COBS bytes between delimiters */

enum glove_type {
    GLOVE_HELLO = 0x01,
    GLOVE_COMMAND = 0x02,
    GLOVE_HEARTBEAT = 0x03,
    GLOVE_ALL_OFF = 0x04,
    GLOVE_HELLO_ACK = 0x81,
    GLOVE_TELEMETRY = 0x82
};

enum glove_actuator { GLOVE_ACT_ERM = 0, GLOVE_ACT_LRA = 1, GLOVE_ACT_VOICE_COIL = 2 };

#define GLOVE_FLAG_READY 0x01
#define GLOVE_FLAG_WATCHDOG 0x02
#define GLOVE_FLAG_REJECTED 0x04

typedef struct {
    uint8_t type;
    uint16_t seq;
    uint32_t timestamp_us;
    uint8_t payload_len;
    uint8_t payload[GLOVE_MAX_PAYLOAD];
} glove_frame_t;

typedef struct {
    uint8_t buf[GLOVE_MAX_ENCODED];
    uint8_t len;
    uint8_t overflow;
    uint16_t crc_errors;
    uint16_t framing_errors;
    uint16_t overflows;
} glove_decoder_t;

/* CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, MSB first, no final XOR. */
uint16_t glove_crc16(const uint8_t *data, size_t len, uint16_t crc);

/* COBS encode len bytes into out (needs len + len/254 + 1 bytes); returns bytes written. */
size_t glove_cobs_encode(const uint8_t *in, size_t len, uint8_t *out);

/* COBS decode; returns decoded length, or -1 on a malformed block. */
int glove_cobs_decode(const uint8_t *in, size_t len, uint8_t *out);

/* Expected payload length for a type, or -1 for an unknown type. */
int glove_payload_len(uint8_t type);

/* Encode a frame (0x00, COBS, 0x00) into out[GLOVE_MAX_FRAME]; returns length or 0. */
size_t glove_encode_frame(uint8_t type, uint16_t seq, uint32_t timestamp_us,
                          const uint8_t *payload, uint8_t payload_len, uint8_t *out);

void glove_decoder_init(glove_decoder_t *d);

/* Feed one byte; returns 1 and fills *out when a valid frame completes, else 0. */
int glove_decoder_feed(glove_decoder_t *d, uint8_t byte, glove_frame_t *out);

#ifdef __cplusplus
}
#endif
#endif

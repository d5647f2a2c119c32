/* Glove device behaviour (docs/glove-protocol.md, "Device behaviour"), portable C99.
 *
 * The board layer (glove.ino for the ESP32, mps2/board.c for the Cortex-M3 that QEMU
 * emulates) owns the clock, the UART and the motor drivers; this core owns the protocol
 * state machine: handshake, COMMAND/ALL_OFF/HEARTBEAT, TELEMETRY replies, the 100 ms
 * watchdog and the WATCHDOG/REJECTED/READY flags. No allocation, no I/O of its own.
 */
#ifndef GLOVE_CORE_H
#define GLOVE_CORE_H

#include "glove_protocol.h"

#ifdef __cplusplus
extern "C" {
#endif

#define GLOVE_WATCHDOG_MS 100u

typedef struct {
    /* Drive all six channels at once: frequency in 0.1 Hz, amplitude 0..255. */
    void (*apply)(void *ctx, const uint16_t *freq_dHz, const uint8_t *amp);
    /* Bytes the transmit path can take now without blocking. */
    size_t (*tx_space)(void *ctx);
    /* Queue len bytes for transmission (called only when tx_space() >= len). */
    void (*tx)(void *ctx, const uint8_t *data, size_t len);
    void *ctx;
} glove_board_t;

typedef struct {
    glove_board_t board;
    glove_decoder_t decoder;
    uint8_t actuator;        /* enum glove_actuator, reported in HELLO_ACK */
    uint16_t max_freq_dHz;   /* COMMANDs above this (with amplitude > 0) are refused; 0: none */
    uint16_t freq_dHz[GLOVE_CHANNELS];
    uint8_t amp[GLOVE_CHANNELS];
    uint8_t ready;           /* READY: a HELLO with our major version came */
    uint8_t watchdog;        /* WATCHDOG: tripped, and no HELLO/ALL_OFF/applied COMMAND since */
    uint8_t armed;           /* the watchdog timer runs (restarted by every valid frame) */
    uint32_t last_valid_ms;
    uint16_t tx_seq;         /* +1 per frame built, dropped ones included */
    uint16_t dropped_tx;
    uint32_t watchdog_trips;
} glove_core_t;

/* Power-up: motors off, not READY, watchdog timer started at now_ms. */
void glove_core_init(glove_core_t *g, const glove_board_t *board, uint8_t actuator,
                     uint16_t max_freq_dHz, uint32_t now_ms);

/* One received byte; now_us is the device clock for reply timestamps. */
void glove_core_rx(glove_core_t *g, uint8_t byte, uint32_t now_ms, uint32_t now_us);

/* Call often (at least every few ms): runs the watchdog. */
void glove_core_tick(glove_core_t *g, uint32_t now_ms);

#ifdef __cplusplus
}
#endif
#endif

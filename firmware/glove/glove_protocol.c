/* Glove link protocol codec; see glove_protocol.h. */
#include "glove_protocol.h"

#include <string.h>

uint16_t glove_crc16(const uint8_t *data, size_t len, uint16_t crc) {
    for (size_t i = 0; i < len; i++) {
        crc ^= (uint16_t)((uint16_t)data[i] << 8);
        for (int b = 0; b < 8; b++) {
            crc = (crc & 0x8000u) ? (uint16_t)((crc << 1) ^ 0x1021u) : (uint16_t)(crc << 1);
        }
    }
    return crc;
}

size_t glove_cobs_encode(const uint8_t *in, size_t len, uint8_t *out) {
    size_t o = 0, start = 0;
    for (;;) {
        size_t lim = start + 254 < len ? start + 254 : len;
        size_t z = start;
        while (z < lim && in[z] != 0) z++;
        if (z < lim) { /* a zero inside this block */
            out[o++] = (uint8_t)(z - start + 1);
            memcpy(out + o, in + start, z - start);
            o += z - start;
            start = z + 1;
        } else {
            out[o++] = (uint8_t)(lim - start + 1);
            memcpy(out + o, in + start, lim - start);
            o += lim - start;
            if (lim >= len) break; /* a full last block needs no empty block after it */
            start = lim;
        }
    }
    return o;
}

int glove_cobs_decode(const uint8_t *in, size_t len, uint8_t *out) {
    size_t i = 0, o = 0;
    while (i < len) {
        uint8_t code = in[i];
        if (code == 0) return -1;
        size_t end = i + code;
        if (end > len) return -1;
        for (size_t k = i + 1; k < end; k++) {
            if (in[k] == 0) return -1;
            out[o++] = in[k];
        }
        i = end;
        if (code < 0xFF && i < len) out[o++] = 0;
    }
    return (int)o;
}

int glove_payload_len(uint8_t type) {
    switch (type) {
        case GLOVE_HELLO: return 2;
        case GLOVE_COMMAND: return 3 * GLOVE_CHANNELS;
        case GLOVE_HEARTBEAT: return 0;
        case GLOVE_ALL_OFF: return 0;
        case GLOVE_HELLO_ACK: return 4;
        case GLOVE_TELEMETRY: return 9 + GLOVE_CHANNELS;
        default: return -1;
    }
}

size_t glove_encode_frame(uint8_t type, uint16_t seq, uint32_t timestamp_us,
                          const uint8_t *payload, uint8_t payload_len, uint8_t *out) {
    uint8_t raw[GLOVE_MAX_RAW];
    if (glove_payload_len(type) != (int)payload_len) return 0;
    raw[0] = type;
    raw[1] = (uint8_t)(seq & 0xFF);
    raw[2] = (uint8_t)(seq >> 8);
    for (int k = 0; k < 4; k++) raw[3 + k] = (uint8_t)(timestamp_us >> (8 * k));
    if (payload_len) memcpy(raw + GLOVE_HEADER, payload, payload_len);
    size_t n = GLOVE_HEADER + payload_len;
    uint16_t crc = glove_crc16(raw, n, 0xFFFF);
    raw[n++] = (uint8_t)(crc & 0xFF);
    raw[n++] = (uint8_t)(crc >> 8);
    out[0] = 0;
    size_t m = glove_cobs_encode(raw, n, out + 1);
    out[1 + m] = 0;
    return m + 2;
}

void glove_decoder_init(glove_decoder_t *d) { memset(d, 0, sizeof *d); }

static int decode_chunk(glove_decoder_t *d, glove_frame_t *out) {
    uint8_t raw[GLOVE_MAX_ENCODED];
    int n = glove_cobs_decode(d->buf, d->len, raw);
    if (n < 0 || n < GLOVE_HEADER + GLOVE_CRC) {
        d->framing_errors++;
        return 0;
    }
    uint16_t crc = (uint16_t)(raw[n - 2] | (raw[n - 1] << 8));
    if (glove_crc16(raw, (size_t)n - GLOVE_CRC, 0xFFFF) != crc) {
        d->crc_errors++;
        return 0;
    }
    int plen = n - GLOVE_HEADER - GLOVE_CRC;
    if (glove_payload_len(raw[0]) != plen) {
        d->framing_errors++;
        return 0;
    }
    out->type = raw[0];
    out->seq = (uint16_t)(raw[1] | (raw[2] << 8));
    out->timestamp_us = (uint32_t)raw[3] | ((uint32_t)raw[4] << 8) | ((uint32_t)raw[5] << 16) |
                        ((uint32_t)raw[6] << 24);
    out->payload_len = (uint8_t)plen;
    if (plen) memcpy(out->payload, raw + GLOVE_HEADER, (size_t)plen);
    return 1;
}

int glove_decoder_feed(glove_decoder_t *d, uint8_t byte, glove_frame_t *out) {
    if (byte != 0) {
        if (d->overflow) return 0;
        if (d->len >= GLOVE_MAX_ENCODED) { /* too long for any frame: drop to next 0x00 */
            d->overflow = 1;
            d->len = 0;
            d->overflows++;
            return 0;
        }
        d->buf[d->len++] = byte;
        return 0;
    }
    if (d->overflow) {
        d->overflow = 0;
        return 0;
    }
    if (d->len == 0) return 0; /* empty frame: idle fill or the leading delimiter */
    int ok = decode_chunk(d, out);
    d->len = 0;
    return ok;
}

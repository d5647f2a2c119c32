/* Glove device behaviour; see glove_core.h and docs/glove-protocol.md. */
#include "glove_core.h"

static void apply(glove_core_t *g, const uint16_t *f, const uint8_t *a) {
    for (int c = 0; c < GLOVE_CHANNELS; c++) {
        g->freq_dHz[c] = f[c];
        g->amp[c] = a[c];
    }
    g->board.apply(g->board.ctx, g->freq_dHz, g->amp);
}

static void all_off(glove_core_t *g) {
    static const uint16_t f0[GLOVE_CHANNELS] = {0};
    static const uint8_t a0[GLOVE_CHANNELS] = {0};
    apply(g, f0, a0);
}

void glove_core_init(glove_core_t *g, const glove_board_t *board, uint8_t actuator,
                     uint16_t max_freq_dHz, uint32_t now_ms) {
    g->board = *board;
    glove_decoder_init(&g->decoder);
    g->actuator = actuator;
    g->max_freq_dHz = max_freq_dHz;
    g->ready = 0;
    g->watchdog = 0;
    g->armed = 1; /* the timer starts at power-up; the motors are already off */
    g->last_valid_ms = now_ms;
    g->tx_seq = 0;
    g->dropped_tx = 0;
    g->watchdog_trips = 0;
    all_off(g);
}

static void send_frame(glove_core_t *g, uint8_t type, const uint8_t *payload, uint8_t len,
                       uint32_t now_us) {
    uint8_t out[GLOVE_MAX_FRAME];
    size_t n = glove_encode_frame(type, g->tx_seq, now_us, payload, len, out);
    g->tx_seq++; /* a dropped reply leaves a gap the host can see */
    if (n == 0) return;
    if (g->board.tx_space(g->board.ctx) < n) { /* never block on sending */
        g->dropped_tx++;
        return;
    }
    g->board.tx(g->board.ctx, out, n);
}

static void send_telemetry(glove_core_t *g, const glove_frame_t *f, uint8_t rejected,
                           uint32_t now_us) {
    uint8_t p[9 + GLOVE_CHANNELS];
    p[0] = (uint8_t)(f->seq & 0xFF);
    p[1] = (uint8_t)(f->seq >> 8);
    for (int k = 0; k < 4; k++) p[2 + k] = (uint8_t)(f->timestamp_us >> (8 * k));
    p[6] = (uint8_t)((g->ready ? GLOVE_FLAG_READY : 0) | (g->watchdog ? GLOVE_FLAG_WATCHDOG : 0) |
                     (rejected ? GLOVE_FLAG_REJECTED : 0));
    p[7] = (uint8_t)(g->decoder.crc_errors & 0xFF);
    p[8] = (uint8_t)(g->decoder.crc_errors >> 8);
    for (int c = 0; c < GLOVE_CHANNELS; c++) p[9 + c] = g->amp[c];
    send_frame(g, GLOVE_TELEMETRY, p, sizeof p, now_us);
}

static void handle(glove_core_t *g, const glove_frame_t *f, uint32_t now_ms, uint32_t now_us) {
    uint8_t rejected = 0, clears_watchdog = 0;
    g->last_valid_ms = now_ms; /* every valid frame feeds the watchdog, refused ones too */
    g->armed = 1;
    switch (f->type) {
        case GLOVE_HELLO: {
            g->ready = f->payload[0] == GLOVE_VERSION_MAJOR;
            g->watchdog = 0;
            all_off(g);
            const uint8_t ack[4] = {GLOVE_VERSION_MAJOR, GLOVE_VERSION_MINOR, GLOVE_CHANNELS,
                                    g->actuator};
            send_frame(g, GLOVE_HELLO_ACK, ack, sizeof ack, now_us);
            return;
        }
        case GLOVE_COMMAND: {
            uint16_t fq[GLOVE_CHANNELS];
            uint8_t aq[GLOVE_CHANNELS];
            rejected = !g->ready;
            for (int c = 0; c < GLOVE_CHANNELS; c++) {
                fq[c] = (uint16_t)(f->payload[3 * c] | (f->payload[3 * c + 1] << 8));
                aq[c] = f->payload[3 * c + 2];
                if (aq[c] && g->max_freq_dHz && fq[c] > g->max_freq_dHz) rejected = 1;
            }
            if (!rejected) { /* all six at once, or nothing */
                apply(g, fq, aq);
                clears_watchdog = 1;
            }
            break;
        }
        case GLOVE_ALL_OFF:
            all_off(g);
            clears_watchdog = 1;
            break;
        case GLOVE_HEARTBEAT:
            break;
        default:
            rejected = 1; /* a device-to-host type */
            break;
    }
    /* The reply still carries WATCHDOG, so the host learns of the trip; then it clears. */
    send_telemetry(g, f, rejected, now_us);
    if (clears_watchdog) g->watchdog = 0;
}

void glove_core_rx(glove_core_t *g, uint8_t byte, uint32_t now_ms, uint32_t now_us) {
    glove_frame_t f;
    if (glove_decoder_feed(&g->decoder, byte, &f)) handle(g, &f, now_ms, now_us);
}

void glove_core_tick(glove_core_t *g, uint32_t now_ms) {
    if (g->armed && (uint32_t)(now_ms - g->last_valid_ms) >= GLOVE_WATCHDOG_MS) {
        all_off(g);
        g->armed = 0;
        g->watchdog = 1;
        g->watchdog_trips++;
    }
}

/* Host harness for glove_protocol.c (built by tests/glove/test_firmware_codec.py).
 * stdin, one request per line:
 *   crc HEX            -> CRC as 4 hex digits
 *   enc T SEQ TS HEX   -> encoded frame as hex (or "error")
 *   dec HEX            -> one line per decoded frame "T SEQ TS HEX", then
 *                         "end CRCERR FRAMEERR OVERFLOWS"
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "../glove_protocol.h"

static size_t unhex(const char *s, uint8_t *out) {
    size_t n = 0;
    while (s[0] && s[1] && s[0] != '\n' && s[0] != '-') {
        unsigned v;
        sscanf(s, "%2x", &v);
        out[n++] = (uint8_t)v;
        s += 2;
    }
    return n;
}

static void hex(const uint8_t *b, size_t n) {
    if (n == 0) printf("-");
    for (size_t i = 0; i < n; i++) printf("%02x", b[i]);
}

int main(void) {
    static char line[1 << 16];
    static uint8_t buf[1 << 15];
    while (fgets(line, sizeof line, stdin)) {
        if (!strncmp(line, "crc ", 4)) {
            size_t n = unhex(line + 4, buf);
            printf("%04x\n", glove_crc16(buf, n, 0xFFFF));
        } else if (!strncmp(line, "enc ", 4)) {
            unsigned t, seq;
            unsigned long ts;
            char p[128];
            if (sscanf(line + 4, "%x %u %lu %127s", &t, &seq, &ts, p) != 4) return 2;
            uint8_t payload[64], out[GLOVE_MAX_FRAME];
            size_t pn = unhex(p, payload);
            size_t n = glove_encode_frame((uint8_t)t, (uint16_t)seq, (uint32_t)ts, payload,
                                          (uint8_t)pn, out);
            if (n == 0) printf("error\n");
            else { hex(out, n); printf("\n"); }
        } else if (!strncmp(line, "dec ", 4)) {
            size_t n = unhex(line + 4, buf);
            glove_decoder_t d;
            glove_frame_t f;
            glove_decoder_init(&d);
            for (size_t i = 0; i < n; i++) {
                if (glove_decoder_feed(&d, buf[i], &f)) {
                    printf("%02x %u %lu ", f.type, f.seq, (unsigned long)f.timestamp_us);
                    hex(f.payload, f.payload_len);
                    printf("\n");
                }
            }
            printf("end %u %u %u\n", d.crc_errors, d.framing_errors, d.overflows);
        } else {
            return 2;
        }
        fflush(stdout);
    }
    return 0;
}

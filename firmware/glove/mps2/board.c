/* Board layer for the Arm MPS2 AN385 (Cortex-M3), as QEMU's `mps2-an385` machine emulates it.
 *
 * UART0 (CMSDK APB UART, 0x40004000) carries the glove link; UART1 (0x40005000) reports
 * every change of the motor outputs as a text line standing in for the PWM hardware:
 *     pwm <t_ms> <a0> .. <a5> <f0_dHz> .. <f5_dHz>\n
 * SysTick on the 25 MHz core clock gives a 1 ms tick. Freestanding: no libc, no heap.
 * The protocol itself is glove_core.c, shared with the ESP32 sketch glove.ino.
 */
#include <stddef.h>
#include <stdint.h>

#include "../glove_core.h"

#define CPU_HZ 25000000u
#define MAX_FREQ_DHZ 10000u /* voice-coil DDS: refuse above 1000.0 Hz (docs: out of range) */

typedef struct {
    volatile uint32_t data, state, ctrl, intstatus, bauddiv;
} cmsdk_uart_t;
#define UART0 ((cmsdk_uart_t *)0x40004000u)
#define UART1 ((cmsdk_uart_t *)0x40005000u)
#define UART_STATE_TXFULL 0x1u
#define UART_STATE_RXFULL 0x2u
#define UART_CTRL_TXEN 0x1u
#define UART_CTRL_RXEN 0x2u

#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)

static volatile uint32_t ticks_ms;

void SysTick_Handler(void) { ticks_ms++; }

static uint32_t now_ms(void) { return ticks_ms; }

static uint32_t now_us(void) {
    uint32_t ms, cvr;
    do { /* a tick between the two reads would mix epochs: read again */
        ms = ticks_ms;
        cvr = SYST_CVR;
    } while (ms != ticks_ms);
    return ms * 1000u + (CPU_HZ / 1000u - 1u - cvr) / (CPU_HZ / 1000000u);
}

/* --- freestanding helpers the codec needs (gcc may also emit calls to these) --- */
void *memcpy(void *dst, const void *src, size_t n) {
    uint8_t *d = dst;
    const uint8_t *s = src;
    while (n--) *d++ = *s++;
    return dst;
}
void *memset(void *dst, int v, size_t n) {
    uint8_t *d = dst;
    while (n--) *d++ = (uint8_t)v;
    return dst;
}

/* --- UART0: the link, with a transmit ring so the core never blocks --- */
#define TX_RING 256u
static uint8_t tx_ring[TX_RING];
static uint32_t tx_head, tx_tail; /* head: next write, tail: next send; free-running */

static size_t link_tx_space(void *ctx) {
    (void)ctx;
    return TX_RING - (tx_head - tx_tail);
}
static void link_tx(void *ctx, const uint8_t *data, size_t len) {
    (void)ctx;
    for (size_t i = 0; i < len; i++) tx_ring[tx_head++ % TX_RING] = data[i];
}
static void link_tx_pump(void) {
    while (tx_tail != tx_head && !(UART0->state & UART_STATE_TXFULL))
        UART0->data = tx_ring[tx_tail++ % TX_RING];
}

/* --- UART1: the PWM report (blocking is fine: it stands in for hardware registers) --- */
static void report_char(char c) {
    while (UART1->state & UART_STATE_TXFULL) {
    }
    UART1->data = (uint8_t)c;
}
static void report_uint(uint32_t v) {
    char buf[10];
    int n = 0;
    do {
        buf[n++] = (char)('0' + v % 10u);
        v /= 10u;
    } while (v);
    report_char(' ');
    while (n) report_char(buf[--n]);
}
static uint8_t shown_amp[GLOVE_CHANNELS];
static uint16_t shown_freq[GLOVE_CHANNELS];
static int shown_once;

static void pwm_apply(void *ctx, const uint16_t *freq_dHz, const uint8_t *amp) {
    (void)ctx;
    int changed = !shown_once;
    for (int c = 0; c < GLOVE_CHANNELS; c++)
        changed |= amp[c] != shown_amp[c] || freq_dHz[c] != shown_freq[c];
    if (!changed) return;
    shown_once = 1;
    report_char('p');
    report_char('w');
    report_char('m');
    report_uint(now_ms());
    for (int c = 0; c < GLOVE_CHANNELS; c++) report_uint(shown_amp[c] = amp[c]);
    for (int c = 0; c < GLOVE_CHANNELS; c++) report_uint(shown_freq[c] = freq_dHz[c]);
    report_char('\n');
}

static glove_core_t core;

int main(void) {
    UART0->bauddiv = CPU_HZ / 1000000u; /* 1 Mbaud on the real board; QEMU ignores the rate */
    UART0->ctrl = UART_CTRL_TXEN | UART_CTRL_RXEN;
    UART1->bauddiv = CPU_HZ / 1000000u;
    UART1->ctrl = UART_CTRL_TXEN;
    SYST_RVR = CPU_HZ / 1000u - 1u;
    SYST_CVR = 0;
    SYST_CSR = 0x7u; /* core clock, interrupt, enable */

    const glove_board_t board = {pwm_apply, link_tx_space, link_tx, NULL};
    glove_core_init(&core, &board, GLOVE_ACT_VOICE_COIL, MAX_FREQ_DHZ, now_ms());
    for (;;) {
        while (UART0->state & UART_STATE_RXFULL)
            glove_core_rx(&core, (uint8_t)UART0->data, now_ms(), now_us());
        glove_core_tick(&core, now_ms());
        link_tx_pump();
    }
}

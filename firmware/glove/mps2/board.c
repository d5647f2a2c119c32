/* Board layer for the Arm MPS2 AN385 (Cortex-M3), as QEMU's `mps2-an385` machine emulates it.
 *
 * UART0 (CMSDK APB UART, 0x40004000) carries the glove link; UART1 (0x40005000) reports
 * every change of the motor outputs as a text line standing in for the PWM hardware:
 *     pwm <t_ms> <a0> .. <a5> <f0_dHz> .. <f5_dHz>\n
 * The clock is the CMSDK APB timer 0 (0x40000000), a 32-bit down-counter on the 25 MHz
 * peripheral clock, read (not interrupt-counted) so that no tick is ever lost, however
 * late an interrupt would come. Between passes the core sleeps (WFI) until UART0 receives
 * or sends a byte or timer 1's 1 kHz tick: a busy-polling guest would starve QEMU's
 * I/O thread and delay the link by tens of ms. Freestanding: no libc, no heap.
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
#define UART_CTRL_TXIRQ 0x4u
#define UART_CTRL_RXIRQ 0x8u
#define UART_INT_TX 0x1u
#define UART_INT_RX 0x2u
#define NVIC_ISER (*(volatile uint32_t *)0xE000E100u)
#define IRQ_UART0_RX 0 /* mps2-an385: UART0 RX, TX on the next line */
#define IRQ_UART0_TX 1
#define IRQ_TIMER1 9

typedef struct {
    volatile uint32_t ctrl, value, reload, intstatus;
} cmsdk_timer_t;
#define TIMER0 ((cmsdk_timer_t *)0x40000000u)
#define TIMER1 ((cmsdk_timer_t *)0x40001000u)
#define TIMER_CTRL_EN 0x1u
#define TIMER_CTRL_IRQ 0x8u
#define TICKS_PER_MS (CPU_HZ / 1000u)
#define TICKS_PER_US (CPU_HZ / 1000000u)

static uint32_t clock_last; /* counter value at the last update */
static uint32_t clock_ms;   /* ms since power-up */
static uint32_t clock_rem;  /* ticks past clock_ms, < TICKS_PER_MS */

/* Advance the clock by the ticks counted down since the last call (wraps every 171 s;
 * the main loop calls this every few µs). */
static void clock_update(void) {
    uint32_t v = TIMER0->value;
    clock_rem += clock_last - v; /* a down-counter: elapsed = last - now, mod 2^32 */
    clock_last = v;
    while (clock_rem >= TICKS_PER_MS) {
        clock_rem -= TICKS_PER_MS;
        clock_ms++;
    }
}

static uint32_t now_ms(void) { return clock_ms; }

static uint32_t now_us(void) { return clock_ms * 1000u + clock_rem / TICKS_PER_US; }

static void clock_start(void) {
    TIMER0->reload = 0xFFFFFFFFu;
    TIMER0->value = 0xFFFFFFFFu;
    TIMER0->ctrl = TIMER_CTRL_EN; /* no interrupt: the clock is read, not counted */
    clock_last = TIMER0->value;
    TIMER1->reload = TICKS_PER_MS - 1u; /* the wake-up tick for the watchdog */
    TIMER1->value = TICKS_PER_MS - 1u;
    TIMER1->ctrl = TIMER_CTRL_EN | TIMER_CTRL_IRQ;
}

/* The handlers only acknowledge: their job is to end the WFI in main(). */
void uart0_rx_irq(void) { UART0->intstatus = UART_INT_RX; }
void uart0_tx_irq(void) { UART0->intstatus = UART_INT_TX; }
void timer1_irq(void) { TIMER1->intstatus = 1u; }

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
    UART0->ctrl = UART_CTRL_TXEN | UART_CTRL_RXEN | UART_CTRL_TXIRQ | UART_CTRL_RXIRQ;
    UART1->bauddiv = CPU_HZ / 1000000u;
    UART1->ctrl = UART_CTRL_TXEN;
    clock_start();
    NVIC_ISER = (1u << IRQ_UART0_RX) | (1u << IRQ_UART0_TX) | (1u << IRQ_TIMER1);

    const glove_board_t board = {pwm_apply, link_tx_space, link_tx, NULL};
    glove_core_init(&core, &board, GLOVE_ACT_VOICE_COIL, MAX_FREQ_DHZ, now_ms());
    for (;;) {
        clock_update();
        while (UART0->state & UART_STATE_RXFULL)
            glove_core_rx(&core, (uint8_t)UART0->data, now_ms(), now_us());
        glove_core_tick(&core, now_ms());
        link_tx_pump();
        /* An interrupt between the checks above and here ends this WFI at once, or
         * at worst the next 1 ms tick does. */
        __asm__ volatile("wfi");
    }
}

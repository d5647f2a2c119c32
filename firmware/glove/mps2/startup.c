/* Cortex-M3 start-up for the MPS2 AN385: vector table, .data/.bss set-up, then main().
 * Interrupts only wake the main loop from WFI (see board.c). */
#include <stdint.h>

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;
int main(void);

void Reset_Handler(void) {
    uint32_t *src = &_sidata, *dst = &_sdata;
    while (dst < &_edata) *dst++ = *src++;
    for (dst = &_sbss; dst < &_ebss;) *dst++ = 0;
    main();
    for (;;) {
    }
}

static void Fault_Handler(void) {
    for (;;) { /* a fault stops the firmware: the host sees silence, the motors stay off */
    }
}

void uart0_rx_irq(void);
void uart0_tx_irq(void);
void timer1_irq(void);

#define V(f) ((uintptr_t)(f))
/* Integers, not function pointers: the first entry is the initial stack pointer.
 * 16 system exceptions, then the external interrupts 0..9 of the MPS2 AN385. */
__attribute__((section(".isr_vector"), used)) static const uintptr_t vectors[26] = {
    V(&_estack),      V(Reset_Handler), V(Fault_Handler), V(Fault_Handler),
    V(Fault_Handler), V(Fault_Handler), V(Fault_Handler), 0,
    0,                0,                0,                V(Fault_Handler),
    V(Fault_Handler), 0,                V(Fault_Handler), V(Fault_Handler),
    V(uart0_rx_irq),  V(uart0_tx_irq),  V(Fault_Handler), V(Fault_Handler),
    V(Fault_Handler), V(Fault_Handler), V(Fault_Handler), V(Fault_Handler),
    V(Fault_Handler), V(timer1_irq),
};

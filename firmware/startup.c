/* Reset and vectors for the emulated Cortex-M4, and the few C library routines GCC may call
 * (the firmware links no C library: -nostdlib, libgcc for nothing but what nm shows). */
#include <stddef.h>
#include <stdint.h>

#include "semihost.h"

/* the linker script's section bounds; only their addresses mean anything */
extern uint32_t _etext[], _sdata[], _edata[], _sbss[], _ebss[], _sstack[], _estack[];
int main(void);

#define STACK_PAINT 0xA5A5A5A5u

void Reset_Handler(void);
void Fault_Handler(void);

static size_t words(const uint32_t *from, const uint32_t *to)
{
    return ((uintptr_t)to - (uintptr_t)from) / sizeof(uint32_t);
}

void Reset_Handler(void)
{
    size_t n_data = words(_sdata, _edata), n_bss = words(_sbss, _ebss);
    for (size_t i = 0; i < n_data; i++) _sdata[i] = _etext[i];
    for (size_t i = 0; i < n_bss; i++) _sbss[i] = 0;
    /* paint the stack below this frame, so main can measure the deepest use */
    uint32_t *sp;
    __asm__ volatile("mov %0, sp" : "=r"(sp));
    size_t n_paint = words(_sstack, sp) - 16;
    for (size_t i = 0; i < n_paint; i++) _sstack[i] = STACK_PAINT;
    sh_exit(main());
}

size_t stack_used(void)
{ /* bytes of the stack ever written since reset: the first unpainted word from the bottom */
    size_t n = words(_sstack, _estack), i = 0;
    while (i < n && _sstack[i] == STACK_PAINT) i++;
    return (n - i) * sizeof(uint32_t);
}

void Fault_Handler(void) { sh_exit(3); }

__attribute__((section(".vectors"), used)) static void (*const vectors[16])(void) = {
    (void (*)(void))_estack, Reset_Handler, Fault_Handler, Fault_Handler, Fault_Handler,
    Fault_Handler, Fault_Handler, 0, 0, 0, 0, Fault_Handler, Fault_Handler, 0, Fault_Handler,
    Fault_Handler,
};

void *memset(void *d, int c, size_t n);
void *memcpy(void *d, const void *s, size_t n);

void *memset(void *d, int c, size_t n)
{
    unsigned char *p = d;
    while (n--) *p++ = (unsigned char)c;
    return d;
}

void *memcpy(void *d, const void *s, size_t n)
{
    unsigned char *p = d;
    const unsigned char *q = s;
    while (n--) *p++ = *q++;
    return d;
}

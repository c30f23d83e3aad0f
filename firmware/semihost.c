#include "semihost.h"

enum { SYS_OPEN = 0x01, SYS_CLOSE = 0x02, SYS_WRITE = 0x05, SYS_READ = 0x06, SYS_EXIT = 0x18 };
enum { MODE_RB = 1, MODE_WB = 5, APP_EXIT = 0x20026, RUNTIME_ERROR = 0x20023 };

static int32_t call(int32_t op, const void *arg)
{
    register int32_t r0 __asm__("r0") = op;
    register const void *r1 __asm__("r1") = arg;
    __asm__ volatile("bkpt 0xab" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

int sh_open(const char *name, int write)
{
    size_t n = 0;
    while (name[n]) n++;
    uint32_t args[3] = {(uint32_t)(uintptr_t)name, write ? MODE_WB : MODE_RB, (uint32_t)n};
    return (int)call(SYS_OPEN, args);
}

size_t sh_read(int fd, void *buf, size_t len)
{ /* SYS_READ returns the number of bytes not read */
    uint32_t args[3] = {(uint32_t)fd, (uint32_t)(uintptr_t)buf, (uint32_t)len};
    return len - (size_t)call(SYS_READ, args);
}

size_t sh_write(int fd, const void *buf, size_t len)
{
    uint32_t args[3] = {(uint32_t)fd, (uint32_t)(uintptr_t)buf, (uint32_t)len};
    return len - (size_t)call(SYS_WRITE, args);
}

void sh_close(int fd)
{
    uint32_t args[1] = {(uint32_t)fd};
    (void)call(SYS_CLOSE, args);
}

void sh_exit(int status)
{ /* 32-bit semihosting: the reason itself in r1 */
    (void)call(SYS_EXIT, (const void *)(uintptr_t)(status ? RUNTIME_ERROR : APP_EXIT));
    for (;;) {}
}

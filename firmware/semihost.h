/* ARM semihosting (BKPT 0xAB): QEMU's -semihosting gives the firmware the host's files. */
#ifndef TIREOBS_SEMIHOST_H
#define TIREOBS_SEMIHOST_H

#include <stddef.h>
#include <stdint.h>

int sh_open(const char *name, int write);          /* a handle, or -1 */
size_t sh_read(int fd, void *buf, size_t len);      /* bytes read */
size_t sh_write(int fd, const void *buf, size_t len); /* bytes written */
void sh_close(int fd);
__attribute__((noreturn)) void sh_exit(int status); /* QEMU exits with 0 for status 0, else 1 */
size_t stack_used(void);                            /* startup.c */

#endif

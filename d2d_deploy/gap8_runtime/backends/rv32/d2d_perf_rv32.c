/* d2d_perf_rv32.c -- the rv32 backend's counter: the minstret CSR (retired instructions; exact
 * and repeatable under qemu -icount shift=0). The rest of the rv32 runtime is
 * backends/common/d2d_runtime_seq.c; build and run flags: gap8_runtime/README.md. */
#include "d2d_runtime.h"

uint32_t d2d_perf_read(void)
{
    uint32_t n;
    /* minstret needs Zicsr, which -march=rv32imac does not name: enable it for this one asm */
    __asm__ volatile(".option push\n\t.option arch, +zicsr\n\tcsrr %0, minstret\n\t.option pop"
                     : "=r"(n));
    return n;
}

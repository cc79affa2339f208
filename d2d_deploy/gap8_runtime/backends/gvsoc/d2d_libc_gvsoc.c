/* d2d_libc_gvsoc.c -- the four C library functions the kernels and GCC's generated code call
 * (memcpy, memmove, memset, memcmp), for the bare-metal GAP8 backend: Debian's picolibc has
 * no rv32imc multilib, so the GVSoC build links no C library (only libgcc). Word-wise when
 * both sides are 4-byte aligned. Compiled without loop-to-libcall rewriting (these ARE the
 * library calls). */
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#define D2D_LIBC __attribute__((optimize("no-tree-loop-distribute-patterns")))

D2D_LIBC void *memcpy(void *restrict dst, const void *restrict src, size_t n)
{
    uint8_t *d = (uint8_t *)dst;
    const uint8_t *s = (const uint8_t *)src;
    if ((((uintptr_t)d | (uintptr_t)s) & 3u) == 0) {
        for (; n >= 4; n -= 4, d += 4, s += 4)
            *(uint32_t *)(void *)d = *(const uint32_t *)(const void *)s;
    }
    while (n--)
        *d++ = *s++;
    return dst;
}

D2D_LIBC void *memmove(void *dst, const void *src, size_t n)
{
    uint8_t *d = (uint8_t *)dst;
    const uint8_t *s = (const uint8_t *)src;
    if (d <= s || d >= s + n)
        return memcpy(dst, src, n);
    while (n--)
        d[n] = s[n];
    return dst;
}

D2D_LIBC void *memset(void *dst, int c, size_t n)
{
    uint8_t *d = (uint8_t *)dst;
    uint32_t w = (uint8_t)c * 0x01010101u;
    for (; n > 0 && ((uintptr_t)d & 3u); n--)
        *d++ = (uint8_t)c;
    for (; n >= 4; n -= 4, d += 4)
        *(uint32_t *)(void *)d = w;
    while (n--)
        *d++ = (uint8_t)c;
    return dst;
}

D2D_LIBC int memcmp(const void *a, const void *b, size_t n)
{
    const uint8_t *x = (const uint8_t *)a, *y = (const uint8_t *)b;
    for (size_t i = 0; i < n; i++)
        if (x[i] != y[i])
            return x[i] < y[i] ? -1 : 1;
    return 0;
}

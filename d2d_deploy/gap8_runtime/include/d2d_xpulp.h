/* d2d_xpulp.h -- the one home of the GAP8 Xpulpv2 instructions the kernels use.
 *
 * Three implementations of the same operations, chosen by the compiler that includes it:
 *  - the GAP toolchain (PULP GCC: __riscv__ defined, RV_ISA_RV32 not; the GAP SDK's own rule
 *    in gap_archi/hal/pulp_io.h): its __builtin_pulp_* builtins; post-increment loads and
 *    hardware loops are plain C, which that compiler turns into p.lw / lp.setup itself;
 *  - any other RISC-V GCC (Debian's riscv64-unknown-elf-gcc, whose binutils have no Xpulp
 *    mnemonics): `.insn` with the encodings of GVSoC's ISA description
 *    (gap_sdk gvsoc/gvsoc/models/cpu/iss/isa_gen/isa_riscv_gen.py, pulp_v2_insns);
 *  - anything else (the host): C with the instructions' documented semantics, so the
 *    D2D_USE_XPULP code paths run and are checked on x86. Signed and unsigned lanes are
 *    distinct here too: sdotsp4 of 0xff lanes is -1 * w, sdotusp4 is 255 * w.
 *
 * Values are passed as uint32_t words holding 4 little-endian byte lanes (lane i = bits
 * 8i..8i+7), which is how a p.lw of 4 consecutive tensor bytes arrives in a register.
 *
 *  d2d_sdotsp4(acc, a, b)   pv.sdotsp.b:  acc + sum_i (int8)a.i * (int8)b.i          (int32)
 *  d2d_sdotusp4(acc, a, b)  pv.sdotusp.b: acc + sum_i (uint8)a.i * (int8)b.i         (int32)
 *  D2D_LW_POSTINC(v, p)     p.lw v, 4(p!):  v = the 4 bytes at p (4-byte aligned); p += 4 bytes
 *  D2D_LBU_POSTINC(v, p)    p.lbu v, 1(p!): v = the byte at p (zero-extended); p += 1 byte
 *  d2d_lw_unaligned(p)      lw at any alignment: the 4 bytes at p (RI5CY splits a misaligned
 *                           word load in two accesses; GVSoC models it)
 *  d2d_clip(x, lo, hi)      p.max + p.min:  min(max(x, lo), hi)   (lo <= hi, any int32)
 *  d2d_clipu_r(x, hi)       p.clipu:        min(max(x, 0), hi)    (hi >= 0)
 *  D2D_HWLOOP_DOT4X1(...)   lp.setup loop of n iterations, each 1 activation word x 4 weight
 *                           words into 4 accumulators (the linear kernel's loop, see below)
 *  d2d_add_sra(x, y, s)     p.addN:         (x + y) >> s, arithmetic (s in 0..31; x + y as int32)
 *  d2d_zero_words(d, n)     lp.setup loop of p.sw x0: n >= 0 zero words at d (word-aligned;
 *                           Debian GCC only, D2D_XPULP_IMPL_INSN)
 *  D2D_MUL_ADD_SRA3(a, b, c, k, l, s)  a = (k * a + l) >> s, likewise b and c (mul, p.addN; the
 *                           3 muls first, so no p.addN waits on the mul just before it)
 *  D2D_HWLOOP_CONV4X3(...)  two nested lp.setup loops: a 4-channel x 3-pixel block of the
 *                           general conv over all window rows (see below)
 *  D2D_CONV4X4_DEFINE(...)  defines a function: 4-channel x 4-pixel blocks of the general conv,
 *                           window, requantization and word stores (see below)
 *  D2D_HWLOOP_CONV3X4(...)  the same for 3 channels x 4 pixels (a last group of 3 channels)
 *  D2D_HWLOOP_C1X12(...)    lp.setup loop over output channels, each 3 rows x 4 pixels of a
 *                           3x3 single-input-channel window, requantized and stored (conv1's loop)
 *  D2D_HWLOOP_C1X8(...)     the same for 1 row x 8 pixels (rows left over by the groups of 3)
 *  D2D_HWLOOP_C1X2(...)     the same for 2 pixels (conv1's row tails)
 */
#ifndef D2D_XPULP_H
#define D2D_XPULP_H

#include <stddef.h>
#include <stdint.h>
#include <string.h>

#if defined(__riscv__) && !defined(RV_ISA_RV32)
#define D2D_XPULP_IMPL_BUILTIN 1
#elif defined(__riscv) && __riscv_xlen == 32
#define D2D_XPULP_IMPL_INSN 1
#else
#define D2D_XPULP_IMPL_HOST 1
#endif

#if defined(__GNUC__)
#define D2D_XPULP_INLINE static inline __attribute__((always_inline))
#else
#define D2D_XPULP_INLINE static inline
#endif

/* ---- GAP toolchain builtins ---------------------------------------------------------- */
#if defined(D2D_XPULP_IMPL_BUILTIN)
typedef signed char d2d_xpulp_v4s __attribute__((vector_size(4)));
typedef unsigned char d2d_xpulp_v4u __attribute__((vector_size(4)));

D2D_XPULP_INLINE int32_t d2d_sdotsp4(int32_t acc, uint32_t a, uint32_t b)
{
    d2d_xpulp_v4s va, vb;
    memcpy(&va, &a, 4);
    memcpy(&vb, &b, 4);
    return __builtin_pulp_sdotsp4(va, vb, acc);
}

D2D_XPULP_INLINE int32_t d2d_sdotusp4(int32_t acc, uint32_t a, uint32_t b)
{
    d2d_xpulp_v4u va;
    d2d_xpulp_v4s vb;
    memcpy(&va, &a, 4);
    memcpy(&vb, &b, 4);
    return __builtin_pulp_sdotusp4(va, vb, acc);
}

D2D_XPULP_INLINE int32_t d2d_clip(int32_t x, int32_t lo, int32_t hi)
{
    return __builtin_pulp_minsi(__builtin_pulp_maxsi(x, lo), hi);
}

D2D_XPULP_INLINE int32_t d2d_clipu_r(int32_t x, int32_t hi)
{
    return __builtin_pulp_clipu_r(x, hi);
}

D2D_XPULP_INLINE int32_t d2d_add_sra(int32_t x, int32_t y, int32_t s)
{
    return (x + y) >> s;
}

/* ---- Debian GCC: .insn with GVSoC's encodings ----------------------------------------- */
#elif defined(D2D_XPULP_IMPL_INSN)
/* pv.sdotsp.b  rd, rs1, rs2: 101110- rs2 rs1 001 rd 1010111 (rd is also read: RRRR) */
D2D_XPULP_INLINE int32_t d2d_sdotsp4(int32_t acc, uint32_t a, uint32_t b)
{
    __asm__(".insn r 0x57, 1, 0x5c, %0, %1, %2" : "+r"(acc) : "r"(a), "r"(b));
    return acc;
}

/* pv.sdotusp.b rd, rs1, rs2: 101010- rs2 rs1 001 rd 1010111 (rs1 unsigned lanes) */
D2D_XPULP_INLINE int32_t d2d_sdotusp4(int32_t acc, uint32_t a, uint32_t b)
{
    __asm__(".insn r 0x57, 1, 0x54, %0, %1, %2" : "+r"(acc) : "r"(a), "r"(b));
    return acc;
}

/* p.max rd, rs1, rs2: 0000010 rs2 rs1 110 rd 0110011; p.min: funct3 100 */
D2D_XPULP_INLINE int32_t d2d_clip(int32_t x, int32_t lo, int32_t hi)
{
    int32_t y;
    __asm__(".insn r 0x33, 6, 0x02, %0, %1, %2" : "=r"(y) : "r"(x), "r"(lo));
    __asm__(".insn r 0x33, 4, 0x02, %0, %1, %2" : "=r"(y) : "r"(y), "r"(hi));
    return y;
}

/* p.clipu rd, rs1, rs2 (register bound, [0, rs2]): 0001010 rs2 rs1 110 rd 0110011 */
D2D_XPULP_INLINE int32_t d2d_clipu_r(int32_t x, int32_t hi)
{
    int32_t y;
    __asm__(".insn r 0x33, 6, 0x0a, %0, %1, %2" : "=r"(y) : "r"(x), "r"(hi));
    return y;
}

/* p.addN rd, rs1, rs2: rd = (rd + rs1) >>a rs2[4:0]: 0100000 rs2 rs1 010 rd 1011011 */
D2D_XPULP_INLINE int32_t d2d_add_sra(int32_t x, int32_t y, int32_t s)
{
    __asm__(".insn r 0x5b, 2, 0x20, %0, %1, %2" : "+r"(x) : "r"(y), "r"(s));
    return x;
}

/* p.lw rd, 4(rs1!): imm rs1 010 rd 0001011; p.lbu rd, 1(rs1!): funct3 100. The asm reads
 * memory the compiler cannot see through the pointer operand: the "m" input says which. */
#define D2D_LW_POSTINC(v, p)                                                             \
    __asm__(".insn i 0x0b, 2, %0, %1, 4"                                                 \
            : "=r"(v), "+r"(p)                                                           \
            : "m"(*(const uint32_t *)(const void *)(p)))
#define D2D_LBU_POSTINC(v, p)                                                            \
    __asm__(".insn i 0x0b, 4, %0, %1, 1"                                                 \
            : "=r"(v), "+r"(p)                                                           \
            : "m"(*(const uint8_t *)(const void *)(p)))

/* ---- host: the documented semantics in C ----------------------------------------------- */
#else
D2D_XPULP_INLINE int32_t d2d_sdotsp4(int32_t acc, uint32_t a, uint32_t b)
{
    for (int i = 0; i < 4; i++)
        acc += (int32_t)(int8_t)(uint8_t)(a >> (8 * i)) * (int32_t)(int8_t)(uint8_t)(b >> (8 * i));
    return acc;
}

D2D_XPULP_INLINE int32_t d2d_sdotusp4(int32_t acc, uint32_t a, uint32_t b)
{
    for (int i = 0; i < 4; i++)
        acc += (int32_t)(uint8_t)(a >> (8 * i)) * (int32_t)(int8_t)(uint8_t)(b >> (8 * i));
    return acc;
}

D2D_XPULP_INLINE int32_t d2d_clip(int32_t x, int32_t lo, int32_t hi)
{
    x = x < lo ? lo : x;
    return x > hi ? hi : x;
}

D2D_XPULP_INLINE int32_t d2d_clipu_r(int32_t x, int32_t hi)
{
    return x < 0 ? 0 : (x > hi ? hi : x);
}

D2D_XPULP_INLINE int32_t d2d_add_sra(int32_t x, int32_t y, int32_t s)
{
    return (x + y) >> s;
}
#endif

/* A word load at any alignment: plain lw on RISC-V (both compilers), memcpy on the host. */
#if defined(__riscv)
D2D_XPULP_INLINE uint32_t d2d_lw_unaligned(const void *p)
{
    uint32_t v;
    __asm__("lw %0, %1" : "=r"(v) : "m"(*(const uint8_t(*)[4])p)); /* "m": offset(base) */
    return v;
}
#else
D2D_XPULP_INLINE uint32_t d2d_lw_unaligned(const void *p)
{
    uint32_t v;
    memcpy(&v, p, 4);
    return v;
}
#endif

/* Post-increment loads where the compiler emits them itself (GAP toolchain) or on the host:
 * plain C (memcpy: the tensors are bytes, the word is their 4 lanes). */
#if !defined(D2D_XPULP_IMPL_INSN)
#define D2D_LW_POSTINC(v, p)                                                             \
    do {                                                                                 \
        memcpy(&(v), (const void *)(p), 4);                                              \
        (p) = (__typeof__(p))(const void *)((const uint8_t *)(p) + 4);                   \
    } while (0)
#define D2D_LBU_POSTINC(v, p)                                                            \
    do {                                                                                 \
        (v) = *(const uint8_t *)(const void *)(p);                                       \
        (p) = (__typeof__(p))(const void *)((const uint8_t *)(p) + 1);                   \
    } while (0)
#endif

/* d2d_zero_words: the zero padding's stores (d2d_zero_pad_hwc), on Debian GCC only: a hardware
 * loop (loop 0) of 2 p.sw x0 per 2 words, where GCC's own loop takes a store, an add and a taken
 * branch a word (elsewhere d2d_pad.c's C loop: the GAP toolchain makes it a hardware loop
 * itself). p.sw rs2, 4(rs1!): imm rs2 rs1 010 imm 0101011; lp.setup's uimm: the body's last
 * instruction is 8 B after it, so 4. */
#if defined(D2D_XPULP_IMPL_INSN)
D2D_XPULP_INLINE void d2d_zero_words(uint32_t *d, int32_t n)
{
    const int32_t pairs = n >> 1;
    if (pairs > 0)
        __asm__ volatile(".option push\n\t.option norvc\n\t"
                         ".insn i 0x7b, 4, x0, %[cnt], 4\n\t"
                         ".insn s 0x2b, 2, x0, 4(%[d])\n\t"
                         ".insn s 0x2b, 2, x0, 4(%[d])\n\t"
                         ".option pop"
                         : [d] "+r"(d)
                         : [cnt] "r"(pairs)
                         : "memory");
    if (n & 1)
        *d = 0;
}
#endif

/* D2D_HWLOOP_DOT4X1(n, sgn, x, w0, w1, w2, w3, a0, a1, a2, a3): n >= 1 iterations of "load
 * one word of x (activations, int8 if sgn else uint8) and one of each weight row w0..w3 (int8),
 * all advanced by 4 bytes, and accumulate a<c> = sdot(x, w<c>)" (the linear kernel's inner
 * loop). x and w0 advance; w1..w3 are read at their fixed distance from w0 (so they may
 * repeat a row) and are left unchanged. On Debian GCC it is one asm block: a hardware loop
 * (lp.setup, loop 0) of 5 p.lw + 4 pv.sdot*, no loop overhead, the two weight registers
 * alternating so no dot product waits on the load just before it. Elsewhere: the same in C. */
#if defined(D2D_XPULP_IMPL_INSN)
/* lp.setup L, rs1, uimm: uimm rs1 100 0000L 1111011 with uimm = (address of the LAST body
 * instruction - address of lp.setup) / 2 (GVSoC's lp_setup_exec and hwloop_check_exec). The
 * body is 9 uncompressed instructions (.option norvc), so uimm = 9 * 4 / 2 = 18.
 * p.lw rd, rs2(rs1) (register offset, no update): 0010000 rs2 rs1 111 rd 0000011. */
#define D2D_XPULP_DOT4X1_ASM(f7, N_, X_, W0_, W1_, W2_, W3_, A0_, A1_, A2_, A3_)                 \
    do {                                                                                 \
        const int32_t d1_ = (int32_t)((const int8_t *)(W1_) - (const int8_t *)(W0_));      \
        const int32_t d2_ = (int32_t)((const int8_t *)(W2_) - (const int8_t *)(W0_)) - 4;  \
        const int32_t d3_ = (int32_t)((const int8_t *)(W3_) - (const int8_t *)(W0_)) - 4;  \
        uint32_t xa_, wa_, wb_;                                                          \
        __asm__ volatile(".option push\n\t.option norvc\n\t"                             \
                         ".insn i 0x7b, 4, x0, %[cnt], 18\n\t"                           \
                         ".insn i 0x0b, 2, %[xa], %[x], 4\n\t"                           \
                         ".insn r 0x03, 7, 0x10, %[wb], %[w0], %[d1]\n\t"                \
                         ".insn i 0x0b, 2, %[wa], %[w0], 4\n\t"                          \
                         ".insn r 0x57, 1, " f7 ", %[a0], %[xa], %[wa]\n\t"              \
                         ".insn r 0x03, 7, 0x10, %[wa], %[w0], %[d2]\n\t"                \
                         ".insn r 0x57, 1, " f7 ", %[a1], %[xa], %[wb]\n\t"              \
                         ".insn r 0x03, 7, 0x10, %[wb], %[w0], %[d3]\n\t"                \
                         ".insn r 0x57, 1, " f7 ", %[a2], %[xa], %[wa]\n\t"              \
                         ".insn r 0x57, 1, " f7 ", %[a3], %[xa], %[wb]\n\t"              \
                         ".option pop"                                                   \
                         : [a0] "+r"(A0_), [a1] "+r"(A1_), [a2] "+r"(A2_), [a3] "+r"(A3_),   \
                           [x] "+r"(X_), [w0] "+r"(W0_), [xa] "=&r"(xa_), [wa] "=&r"(wa_), \
                           [wb] "=&r"(wb_)                                               \
                         : [cnt] "r"(N_), [d1] "r"(d1_), [d2] "r"(d2_), [d3] "r"(d3_)     \
                         : "memory");                                                    \
    } while (0)
#define D2D_HWLOOP_DOT4X1(n, sgn, ...)                                                   \
    do {                                                                                 \
        if (sgn)                                                                         \
            D2D_XPULP_DOT4X1_ASM("0x5c", n, __VA_ARGS__);                                \
        else                                                                             \
            D2D_XPULP_DOT4X1_ASM("0x54", n, __VA_ARGS__);                                \
    } while (0)
#else
#define D2D_HWLOOP_DOT4X1(n, sgn, x, w0, w1, w2, w3, a0, a1, a2, a3)                     \
    do {                                                                                 \
        const int8_t *v1_ = (const int8_t *)(w1), *v2_ = (const int8_t *)(w2);           \
        const int8_t *v3_ = (const int8_t *)(w3);                                        \
        for (int32_t it_ = 0; it_ < (int32_t)(n); it_++) {                               \
            uint32_t xa_, wa_, wb_, wc_, wd_;                                            \
            D2D_LW_POSTINC(xa_, x); D2D_LW_POSTINC(wa_, w0);                             \
            D2D_LW_POSTINC(wb_, v1_); D2D_LW_POSTINC(wc_, v2_); D2D_LW_POSTINC(wd_, v3_); \
            a0 = sgn ? d2d_sdotsp4(a0, xa_, wa_) : d2d_sdotusp4(a0, xa_, wa_);           \
            a1 = sgn ? d2d_sdotsp4(a1, xa_, wb_) : d2d_sdotusp4(a1, xa_, wb_);           \
            a2 = sgn ? d2d_sdotsp4(a2, xa_, wc_) : d2d_sdotusp4(a2, xa_, wc_);           \
            a3 = sgn ? d2d_sdotsp4(a3, xa_, wd_) : d2d_sdotusp4(a3, xa_, wd_);           \
        }                                                                                \
    } while (0)
#endif

#if defined(D2D_XPULP_IMPL_INSN)
#define D2D_MUL_ADD_SRA3(a, b, c, k, l, s)                                                \
    __asm__("mul %0, %0, %3\n\tmul %1, %1, %3\n\tmul %2, %2, %3\n\t"                    \
            ".insn r 0x5b, 2, 0x20, %0, %4, %5\n\t.insn r 0x5b, 2, 0x20, %1, %4, %5\n\t"   \
            ".insn r 0x5b, 2, 0x20, %2, %4, %5"                                          \
            : "+&r"(a), "+&r"(b), "+&r"(c) : "r"(k), "r"(l), "r"(s))
#else
#define D2D_MUL_ADD_SRA3(a, b, c, k, l, s)                                                \
    do {                                                                                 \
        (a) = d2d_add_sra((k) * (a), (l), (s));                                          \
        (b) = d2d_add_sra((k) * (b), (l), (s));                                          \
        (c) = d2d_add_sra((k) * (c), (l), (s));                                          \
    } while (0)
#endif

/* D2D_HWLOOP_CONV4X3(rows, words, xj, sgn, x0, x1, x2, w0, w1, w2, w3, a00, a01, a02, a10, ..., a32):
 * the general conv's window for 4 output channels x 3 pixels: a<c><p> = the sum over `rows`
 * segments of `words` words (both >= 1) of sdot(word of x<p>, word of w<c>), the activation
 * runs x0..x2 (int8 lanes if sgn, else uint8) moving on by xj bytes from the end of one segment
 * to the start of the next, the weight rows w0..w3 (int8) contiguous across segments (a window
 * whose columns are not clipped). All 7 pointers 4-byte aligned (xj too); they are inputs only
 * (x1, x2 and w1..w3 are read at their fixed distance from x0 and w0, so rows may repeat); the
 * 12 accumulators are outputs, starting from 0. On Debian GCC it is one asm block: two nested
 * hardware loops (loop 1 over the segments, loop 0 over their words) whose body is 7 loads
 * (p.lw post-increment for x0 and w0, register-offset p.lw for the other rows) and 12
 * pv.sdot*, every word loaded 2 or more instructions before its first use (no load-use
 * stall), no loop overhead but one add per segment. Elsewhere: the same in C. */
#if defined(D2D_XPULP_IMPL_INSN)
/* lp.setup L, rs1, uimm (L = the rd field: x0 = loop 0, x1 = loop 1); uimm = (address of the
 * loop's last instruction - address of its lp.setup) / 2: 38 for the inner body of 19
 * instructions, 42 for the outer one (inner lp.setup + 19 + the add). */
#define D2D_XPULP_CONV4X3_ASM(f7, ROWS_, WORDS_, XJ_, X0_, X1_, X2_, W0_, W1_, W2_, W3_, A00_, A01_, A02_, \
                              A10_, A11_, A12_, A20_, A21_, A22_, A30_, A31_, A32_)       \
    do {                                                                                 \
        const uint8_t *xp_ = (const uint8_t *)(X0_);                                     \
        const int8_t *wp_ = (const int8_t *)(W0_);                                       \
        const int32_t dx1_ = (int32_t)((const uint8_t *)(X1_) - xp_) - 4;                 \
        const int32_t dx2_ = (int32_t)((const uint8_t *)(X2_) - xp_) - 4;                 \
        const int32_t dw1_ = (int32_t)((const int8_t *)(W1_) - wp_) - 4;                  \
        const int32_t dw2_ = (int32_t)((const int8_t *)(W2_) - wp_) - 4;                  \
        const int32_t dw3_ = (int32_t)((const int8_t *)(W3_) - wp_) - 4;                  \
        uint32_t xa_, xb_, xc_, wa_, wb_;                                                \
        __asm__ volatile(".option push\n\t.option norvc\n\t"                             \
                         "li %[a00], 0\n\tli %[a01], 0\n\tli %[a02], 0\n\t"              \
                         "li %[a10], 0\n\tli %[a11], 0\n\tli %[a12], 0\n\t"              \
                         "li %[a20], 0\n\tli %[a21], 0\n\tli %[a22], 0\n\t"              \
                         "li %[a30], 0\n\tli %[a31], 0\n\tli %[a32], 0\n\t"              \
                         ".insn i 0x7b, 4, x1, %[rows], 42\n\t"                          \
                         ".insn i 0x7b, 4, x0, %[words], 38\n\t"                         \
                         ".insn i 0x0b, 2, %[wa], %[w0], 4\n\t"                          \
                         ".insn i 0x0b, 2, %[xa], %[x0], 4\n\t"                          \
                         ".insn r 0x03, 7, 0x10, %[xb], %[x0], %[dx1]\n\t"               \
                         ".insn r 0x03, 7, 0x10, %[xc], %[x0], %[dx2]\n\t"               \
                         ".insn r 0x03, 7, 0x10, %[wb], %[w0], %[dw1]\n\t"               \
                         ".insn r 0x57, 1, " f7 ", %[a00], %[xa], %[wa]\n\t"             \
                         ".insn r 0x57, 1, " f7 ", %[a01], %[xb], %[wa]\n\t"             \
                         ".insn r 0x57, 1, " f7 ", %[a02], %[xc], %[wa]\n\t"             \
                         ".insn r 0x03, 7, 0x10, %[wa], %[w0], %[dw2]\n\t"               \
                         ".insn r 0x57, 1, " f7 ", %[a10], %[xa], %[wb]\n\t"             \
                         ".insn r 0x57, 1, " f7 ", %[a11], %[xb], %[wb]\n\t"             \
                         ".insn r 0x57, 1, " f7 ", %[a12], %[xc], %[wb]\n\t"             \
                         ".insn r 0x03, 7, 0x10, %[wb], %[w0], %[dw3]\n\t"               \
                         ".insn r 0x57, 1, " f7 ", %[a20], %[xa], %[wa]\n\t"             \
                         ".insn r 0x57, 1, " f7 ", %[a21], %[xb], %[wa]\n\t"             \
                         ".insn r 0x57, 1, " f7 ", %[a22], %[xc], %[wa]\n\t"             \
                         ".insn r 0x57, 1, " f7 ", %[a30], %[xa], %[wb]\n\t"             \
                         ".insn r 0x57, 1, " f7 ", %[a31], %[xb], %[wb]\n\t"             \
                         ".insn r 0x57, 1, " f7 ", %[a32], %[xc], %[wb]\n\t"             \
                         "add %[x0], %[x0], %[xj]\n\t"                                   \
                         ".option pop"                                                   \
                         : [a00] "=&r"(A00_), [a01] "=&r"(A01_), [a02] "=&r"(A02_), [a10] "=&r"(A10_), \
                           [a11] "=&r"(A11_), [a12] "=&r"(A12_), [a20] "=&r"(A20_), [a21] "=&r"(A21_), \
                           [a22] "=&r"(A22_), [a30] "=&r"(A30_), [a31] "=&r"(A31_), [a32] "=&r"(A32_), \
                           [x0] "+r"(xp_), [w0] "+r"(wp_), [xa] "=&r"(xa_), [xb] "=&r"(xb_),   \
                           [xc] "=&r"(xc_), [wa] "=&r"(wa_), [wb] "=&r"(wb_)             \
                         : [rows] "r"(ROWS_), [words] "r"(WORDS_), [xj] "r"(XJ_), [dx1] "r"(dx1_), \
                           [dx2] "r"(dx2_), [dw1] "r"(dw1_), [dw2] "r"(dw2_), [dw3] "r"(dw3_) \
                         : "memory");                                                    \
    } while (0)
#define D2D_HWLOOP_CONV4X3(rows, words, xj, sgn, ...)                                    \
    do {                                                                                 \
        if (sgn)                                                                         \
            D2D_XPULP_CONV4X3_ASM("0x5c", rows, words, xj, __VA_ARGS__);                 \
        else                                                                             \
            D2D_XPULP_CONV4X3_ASM("0x54", rows, words, xj, __VA_ARGS__);                 \
    } while (0)
#else
#define D2D_XPULP_SDOT_(sgn, acc, a, b) ((sgn) ? d2d_sdotsp4((acc), (a), (b)) : d2d_sdotusp4((acc), (a), (b)))
#define D2D_HWLOOP_CONV4X3(rows, words, xj, sgn, x0, x1, x2, w0, w1, w2, w3, a00, a01, a02, a10, a11, a12, \
                           a20, a21, a22, a30, a31, a32)                                 \
    do {                                                                                 \
        const uint8_t *p0_ = (const uint8_t *)(x0), *p1_ = (const uint8_t *)(x1);        \
        const uint8_t *p2_ = (const uint8_t *)(x2);                                      \
        const int8_t *v0_ = (const int8_t *)(w0), *v1_ = (const int8_t *)(w1);           \
        const int8_t *v2_ = (const int8_t *)(w2), *v3_ = (const int8_t *)(w3);           \
        a00 = a01 = a02 = a10 = a11 = a12 = a20 = a21 = a22 = a30 = a31 = a32 = 0;        \
        for (int32_t r_ = 0; r_ < (int32_t)(rows); r_++) {                               \
            for (int32_t it_ = 0; it_ < (int32_t)(words); it_++) {                       \
                uint32_t xa_, xb_, xc_, wv_;                                             \
                D2D_LW_POSTINC(xa_, p0_); D2D_LW_POSTINC(xb_, p1_); D2D_LW_POSTINC(xc_, p2_); \
                D2D_LW_POSTINC(wv_, v0_);                                                \
                a00 = D2D_XPULP_SDOT_(sgn, a00, xa_, wv_); a01 = D2D_XPULP_SDOT_(sgn, a01, xb_, wv_); \
                a02 = D2D_XPULP_SDOT_(sgn, a02, xc_, wv_);                               \
                D2D_LW_POSTINC(wv_, v1_);                                                \
                a10 = D2D_XPULP_SDOT_(sgn, a10, xa_, wv_); a11 = D2D_XPULP_SDOT_(sgn, a11, xb_, wv_); \
                a12 = D2D_XPULP_SDOT_(sgn, a12, xc_, wv_);                               \
                D2D_LW_POSTINC(wv_, v2_);                                                \
                a20 = D2D_XPULP_SDOT_(sgn, a20, xa_, wv_); a21 = D2D_XPULP_SDOT_(sgn, a21, xb_, wv_); \
                a22 = D2D_XPULP_SDOT_(sgn, a22, xc_, wv_);                               \
                D2D_LW_POSTINC(wv_, v3_);                                                \
                a30 = D2D_XPULP_SDOT_(sgn, a30, xa_, wv_); a31 = D2D_XPULP_SDOT_(sgn, a31, xb_, wv_); \
                a32 = D2D_XPULP_SDOT_(sgn, a32, xc_, wv_);                               \
            }                                                                            \
            p0_ += (xj); p1_ += (xj); p2_ += (xj);                                       \
        }                                                                                \
    } while (0)
#endif

/* d2d_conv4x4_t and D2D_CONV4X4_DEFINE(name, sgn, lo0): the general conv's 4-channel x
 * 4-pixel blocks, whole window, requantization and stores included. One call runs `blocks`
 * blocks of one output row, each 4 pixels on from the one before: `groups` groups of 4 output
 * channels of the first block (from the channel x, o, w, kappa, lambda point at), then all
 * `groups_full` groups (from channel 0) of each further block, `groups_last` of the last one.
 * A block's 4 pixels are x_step input bytes apart and their windows unclipped; every pointer,
 * step and jump is a multiple of 4 bytes, and out_c (o_step) too, so each pixel's 4 output
 * channels are one word. Per group of channels c0..c0+3 and pixels p = 0..3:
 *     a[c][p] = sum over `rows` segments of `words` words of sdot(x word of pixel p, w word of
 *               channel c)           (activations int8 if sgn, else uint8; weights int8)
 *     byte c - c0 of the word at o + p * o_step = clamp((kappa[c] * a[c][p] + lambda[c]) >> shift,
 *               lo, hi)              (ir.py requantization; lo0: lo is 0)
 * The struct is the call's working state (the routine updates the fields marked so); the
 * rest are the layer's constants, at fixed offsets (the asm reads them by offset).
 * On Debian's GCC the function is one assembly routine using all 30 allocatable registers
 * (16 accumulators, 4 activation and 2 weight words, the x, w and o pointers, x's and w's
 * steps, the struct pointer; the callee-saved ones, gp and tp saved and restored; nothing else
 * runs on a cluster core meanwhile, no interrupts): the window's first word with pv.dot*
 * (which starts the sums: no zeroing), the rest of its first row in a hardware loop, the other
 * rows in two nested hardware loops, each body 8 p.lw with register post-increment (x by
 * x_step, x_step, x_step, x_back; w by K, K, K, w_back) and 16 pv.sdot*, every word loaded 2+
 * instructions before its first use; then per
 * channel 1 lw of kappa and of lambda, 4 mul, 4 p.addN, 4 clamps; per pixel pv.packhi.b +
 * pv.packlo.b and one p.sw with register post-increment. Elsewhere: the same in C. */
typedef struct d2d_conv4x4 {
    const uint8_t *x;      /*   0: pixel 0's first window word of the current block (updated) */
    uint8_t *o;            /*   4: pixel 0's output at the current group (updated) */
    const int8_t *w;       /*   8: weight row of the current group's first channel (updated) */
    const int32_t *kappa;  /*  12: kappa of that channel (updated) */
    const int32_t *lambda; /*  16: lambda likewise (updated) */
    int32_t groups;        /*  20: groups of the current block left (updated; >= 1 on entry) */
    int32_t x_step;        /*  24: input bytes from one pixel's window to the next pixel's */
    int32_t x_back;        /*  28: 4 - 3 * x_step */
    int32_t K;             /*  32: weight row bytes (= rows * words * 4) */
    int32_t w_back;        /*  36: 4 - 3 * K */
    int32_t words;         /*  40: words per window row (>= 1) */
    int32_t rows;          /*  44: window rows (>= 1) */
    int32_t x_jump;        /*  48: input bytes from the end of a window row to the next row's start */
    int32_t x_rewind;      /*  52: -(rows * (4 * words + x_jump)) */
    int32_t w_next;        /*  56: 3 * K (after a window w is one row on) */
    int32_t o_step;        /*  60: output pixel stride (out_c bytes) */
    int32_t shift;         /*  64: 0..31 */
    int32_t lo, hi;        /*  68, 72: the clamp */
    int32_t o_back;        /*  76: 4 - 3 * o_step */
    int32_t blocks;        /*  80: blocks left, the current one included (updated; >= 1 on entry) */
    int32_t groups_full;   /*  84: groups of a block after the first */
    int32_t groups_last;   /*  88: groups of the last block (when blocks > 1 on entry) */
    int32_t x_next;        /*  92: 4 * x_step */
    int32_t o_next;        /*  96: 3 * o_step (o after a block's last group -> next block's) */
    const int8_t *w0;      /* 100: weights, kappa and lambda of channel 0 */
    const int32_t *kappa0; /* 104 */
    const int32_t *lambda0; /* 108 */
    int32_t words_m1;      /* 112: words - 1 */
    int32_t rows_m1;       /* 116: rows - 1 */
} d2d_conv4x4_t;

#if defined(D2D_XPULP_IMPL_INSN)
/* the asm's field offsets */
typedef char d2d_conv4x4_offsets_ok[(offsetof(d2d_conv4x4_t, groups) == 20 && offsetof(d2d_conv4x4_t, x_jump) == 48
                                     && offsetof(d2d_conv4x4_t, o_back) == 76
                                     && offsetof(d2d_conv4x4_t, rows_m1) == 116) ? 1 : -1];
/* the 4 accumulators of channel c (pixels 0..3): s0-s3, s4-s7, s8-s11, t3-t6; kappa a5 and
 * lambda a6 loaded with p.lw post-increment through a1, a2; shift a3, hi a4, lo gp */
#define D2D_XPULP_C4_REQ(a, b, c, d, clamp)                                              \
    ".insn i 0x0b, 2, a5, a1, 4\n\t.insn i 0x0b, 2, a6, a2, 4\n\t"                         \
    "mul " a ", " a ", a5\n\tmul " b ", " b ", a5\n\tmul " c ", " c ", a5\n\tmul " d ", " d ", a5\n\t" \
    ".insn r 0x5b, 2, 0x20, " a ", a6, a3\n\t.insn r 0x5b, 2, 0x20, " b ", a6, a3\n\t"   \
    ".insn r 0x5b, 2, 0x20, " c ", a6, a3\n\t.insn r 0x5b, 2, 0x20, " d ", a6, a3\n\t"   \
    clamp(a) clamp(b) clamp(c) clamp(d)
/* p.clipu rd, rd, hi; p.max rd, rd, lo + p.min rd, rd, hi (gp holds lo, w_back reloaded after) */
#define D2D_XPULP_C4_CLIPU(r) ".insn r 0x33, 6, 0x0a, " r ", " r ", a4\n\t"
#define D2D_XPULP_C4_MAXMIN(r) ".insn r 0x33, 6, 0x02, " r ", " r ", gp\n\t.insn r 0x33, 4, 0x02, " r ", " r ", a4\n\t"
#define D2D_XPULP_C4_LO_0 "lw gp, 68(a0)\n\t"
#define D2D_XPULP_C4_LO_1 ""
#define D2D_XPULP_C4_WBACK_0 "lw gp, 36(a0)\n\t"
#define D2D_XPULP_C4_WBACK_1 ""
/* pv.packhi.b rd, rs1, rs2: rd = rs1.b0 << 24 | rs2.b0 << 16 | rd.h0 (funct7 1101100);
 * pv.packlo.b: rd = rd.h1 << 16 | rs1.b0 << 8 | rs2.b0 (funct7 1110000);
 * p.sw rs2, rs3(rs1!): rs3 in the rd field, 0000000 rs2 rs1 110 rs3 0101011 (o in tp) */
#define D2D_XPULP_C4_STORE(c3, c2, c1, c0, inc)                                          \
    ".insn r 0x57, 1, 0x6c, " c3 ", " c3 ", " c2 "\n\t"                                   \
    ".insn r 0x57, 1, 0x70, " c3 ", " c1 ", " c0 "\n\t"                                   \
    ".insn r 0x2b, 6, 0, " inc ", tp, " c3 "\n\t"
#define D2D_XPULP_C4_SDOT4(f7, c0, c1, c2, c3, w)                                        \
    ".insn r 0x57, 1, " f7 ", " c0 ", a1, " w "\n\t.insn r 0x57, 1, " f7 ", " c1 ", a2, " w "\n\t" \
    ".insn r 0x57, 1, " f7 ", " c2 ", a3, " w "\n\t.insn r 0x57, 1, " f7 ", " c3 ", a4, " w "\n\t"
/* One window word of the 4 pixels x 4 channels: 8 p.lw (register post-increment) and 16 dot
 * products (f7: pv.sdot* accumulating, pv.dot* starting the sums). */
#define D2D_XPULP_C4_BODY(f7)                                                            \
    ".insn r 0x0b, 7, 0x10, a5, t0, ra\n\t"                                              \
    ".insn r 0x0b, 7, 0x10, a1, a7, t1\n\t"                                              \
    ".insn r 0x0b, 7, 0x10, a2, a7, t1\n\t"                                              \
    ".insn r 0x0b, 7, 0x10, a3, a7, t1\n\t"                                              \
    ".insn r 0x0b, 7, 0x10, a4, a7, t2\n\t"                                              \
    ".insn r 0x57, 1, " f7 ", s0, a1, a5\n\t.insn r 0x57, 1, " f7 ", s1, a2, a5\n\t"     \
    ".insn r 0x0b, 7, 0x10, a6, t0, ra\n\t"                                              \
    ".insn r 0x57, 1, " f7 ", s2, a3, a5\n\t.insn r 0x57, 1, " f7 ", s3, a4, a5\n\t"     \
    ".insn r 0x0b, 7, 0x10, a5, t0, ra\n\t"                                              \
    D2D_XPULP_C4_SDOT4(f7, "s4", "s5", "s6", "s7", "a6")                                 \
    ".insn r 0x0b, 7, 0x10, a6, t0, gp\n\t"                                              \
    D2D_XPULP_C4_SDOT4(f7, "s8", "s9", "s10", "s11", "a5")                               \
    D2D_XPULP_C4_SDOT4(f7, "t3", "t4", "t5", "t6", "a6")
/* Registers: x a7, w t0, o tp, x_step t1, x_back t2, K ra, w_back gp, the struct a0.
 * lp.setup L, rs1, uimm: uimm = (address of the loop's last instruction - the lp.setup's) / 2:
 * 48 for an inner body of 24, 56 for the outer one (the inner lp.setup, 24, 3 at the row end).
 * A window of one word per row skips the first row's loop, one of one row the outer loop.
 * p.lw rd, rs2(rs1!): 0010000 rs2 rs1 111 rd 0001011. */
#define D2D_XPULP_CONV4X4_ASM(name, f7, dot, clamp, load_lo, reload_wback)                   \
    __asm__(".pushsection .text.d2d_conv_hot, \"ax\", @progbits\n\t.balign 4\n\t"        \
            ".globl " name "\n\t.type " name ", @function\n"                                 \
            name ":\n\t"                                                                 \
            ".option push\n\t.option norvc\n\t"                                          \
            "addi sp, sp, -64\n\t"                                                       \
            "sw s0, 0(sp)\n\tsw s1, 4(sp)\n\tsw s2, 8(sp)\n\tsw s3, 12(sp)\n\t"          \
            "sw s4, 16(sp)\n\tsw s5, 20(sp)\n\tsw s6, 24(sp)\n\tsw s7, 28(sp)\n\t"        \
            "sw s8, 32(sp)\n\tsw s9, 36(sp)\n\tsw s10, 40(sp)\n\tsw s11, 44(sp)\n\t"      \
            "sw ra, 48(sp)\n\tsw gp, 52(sp)\n\tsw tp, 56(sp)\n\t"                        \
            "lw a7, 0(a0)\n\tlw tp, 4(a0)\n\tlw t0, 8(a0)\n\tlw t1, 24(a0)\n\t"           \
            "lw t2, 28(a0)\n\tlw ra, 32(a0)\n\tlw gp, 36(a0)\n"                          \
            "1:\n\t"                                                                     \
            D2D_XPULP_C4_BODY(dot)                                                       \
            "lw a2, 112(a0)\n\tbeqz a2, 4f\n\t"                                            \
            ".insn i 0x7b, 4, x0, a2, 48\n\t"                                            \
            D2D_XPULP_C4_BODY(f7)                                                        \
            "4:\n\t"                                                                     \
            "lw a1, 116(a0)\n\tlw a3, 48(a0)\n\tlw a2, 40(a0)\n\tadd a7, a7, a3\n\t"      \
            "beqz a1, 5f\n\t"                                                             \
            ".insn i 0x7b, 4, x1, a1, 56\n\t"                                            \
            ".insn i 0x7b, 4, x0, a2, 48\n\t"                                            \
            D2D_XPULP_C4_BODY(f7)                                                        \
            "lw a1, 48(a0)\n\tlw a2, 40(a0)\n\tadd a7, a7, a1\n"                        \
            "5:\n\t"                                                                     \
            "lw a1, 52(a0)\n\tlw a2, 56(a0)\n\tlw a3, 64(a0)\n\t"                        \
            "add a7, a7, a1\n\tadd t0, t0, a2\n\t"                                       \
            "lw a1, 12(a0)\n\tlw a2, 16(a0)\n\tlw a4, 72(a0)\n\t" load_lo                 \
            D2D_XPULP_C4_REQ("s0", "s1", "s2", "s3", clamp)                        \
            D2D_XPULP_C4_REQ("s4", "s5", "s6", "s7", clamp)                        \
            D2D_XPULP_C4_REQ("s8", "s9", "s10", "s11", clamp)                      \
            D2D_XPULP_C4_REQ("t3", "t4", "t5", "t6", clamp)                       \
            reload_wback                                                                 \
            "lw a5, 60(a0)\n\tlw a6, 76(a0)\n\t"                                         \
            "sw a1, 12(a0)\n\tsw a2, 16(a0)\n\t"                                         \
            D2D_XPULP_C4_STORE("t3", "s8", "s4", "s0", "a5")                            \
            D2D_XPULP_C4_STORE("t4", "s9", "s5", "s1", "a5")                            \
            D2D_XPULP_C4_STORE("t5", "s10", "s6", "s2", "a5")                           \
            D2D_XPULP_C4_STORE("t6", "s11", "s7", "s3", "a6")                           \
            "lw a1, 20(a0)\n\taddi a1, a1, -1\n\tsw a1, 20(a0)\n\tbnez a1, 1b\n\t"        \
            "lw a1, 80(a0)\n\tlw a2, 84(a0)\n\tlw a3, 92(a0)\n\taddi a1, a1, -1\n\t"      \
            "sw a1, 80(a0)\n\tbeqz a1, 2f\n\t"                                           \
            "li a4, 1\n\tbne a1, a4, 3f\n\tlw a2, 88(a0)\n"                               \
            "3:\n\t"                                                                     \
            "sw a2, 20(a0)\n\tadd a7, a7, a3\n\tlw a3, 96(a0)\n\tlw t0, 100(a0)\n\t"       \
            "lw a1, 104(a0)\n\tlw a2, 108(a0)\n\tadd tp, tp, a3\n\t"                       \
            "sw a1, 12(a0)\n\tsw a2, 16(a0)\n\tj 1b\n"                                    \
            "2:\n\t"                                                                     \
            "lw s0, 0(sp)\n\tlw s1, 4(sp)\n\tlw s2, 8(sp)\n\tlw s3, 12(sp)\n\t"          \
            "lw s4, 16(sp)\n\tlw s5, 20(sp)\n\tlw s6, 24(sp)\n\tlw s7, 28(sp)\n\t"        \
            "lw s8, 32(sp)\n\tlw s9, 36(sp)\n\tlw s10, 40(sp)\n\tlw s11, 44(sp)\n\t"      \
            "lw ra, 48(sp)\n\tlw gp, 52(sp)\n\tlw tp, 56(sp)\n\t"                        \
            "addi sp, sp, 64\n\tret\n\t"                                                 \
            ".option pop\n\t.size " name ", .-" name "\n\t.popsection\n\t")
/* D2D_CONV4X4_DEFINE(name, sgn, lo0): defines void name(d2d_conv4x4_t *) (file scope; sgn and
 * lo0 are the literals 0 or 1). pv.sdotusp.b funct7 0x54, pv.sdotsp.b 0x5c; pv.dotusp.b 0x44,
 * pv.dotsp.b 0x4c. */
#define D2D_XPULP_C4_F7_0 "0x54"
#define D2D_XPULP_C4_F7_1 "0x5c"
#define D2D_XPULP_C4_DOT_0 "0x44"
#define D2D_XPULP_C4_DOT_1 "0x4c"
#define D2D_XPULP_C4_CLAMP_0 D2D_XPULP_C4_MAXMIN
#define D2D_XPULP_C4_CLAMP_1 D2D_XPULP_C4_CLIPU
#define D2D_CONV4X4_DEFINE(name, sgn, lo0)                                               \
    void name(d2d_conv4x4_t *p);                                                         \
    D2D_XPULP_CONV4X4_ASM(#name, D2D_XPULP_C4_F7_##sgn, D2D_XPULP_C4_DOT_##sgn, D2D_XPULP_C4_CLAMP_##lo0, \
                          D2D_XPULP_C4_LO_##lo0, D2D_XPULP_C4_WBACK_##lo0);
#else
D2D_XPULP_INLINE void d2d_conv4x4_c(d2d_conv4x4_t *p, int sgn, int lo0)
{
    for (;;) {
        do {
            int32_t a[4][4] = {{0}};
            const uint8_t *x = p->x;
            const int8_t *w = p->w;
            for (int32_t r = 0; r < p->rows; r++) {
                for (int32_t i = 0; i < p->words; i++) {
                    uint32_t xv[4], wv;
                    for (int32_t q = 0; q < 4; q++) {
                        memcpy(&xv[q], x, 4);
                        x += q < 3 ? p->x_step : p->x_back;
                    }
                    for (int32_t c = 0; c < 4; c++) {
                        memcpy(&wv, w, 4);
                        w += c < 3 ? p->K : p->w_back;
                        for (int32_t q = 0; q < 4; q++)
                            a[c][q] = sgn ? d2d_sdotsp4(a[c][q], xv[q], wv) : d2d_sdotusp4(a[c][q], xv[q], wv);
                    }
                }
                x += p->x_jump;
            }
            p->x = x + p->x_rewind;
            p->w = w + p->w_next;
            for (int32_t q = 0; q < 4; q++) {
                for (int32_t c = 0; c < 4; c++) {
                    const int32_t y = d2d_add_sra(p->kappa[c] * a[c][q], p->lambda[c], p->shift);
                    p->o[c] = (uint8_t)(lo0 ? d2d_clipu_r(y, p->hi) : d2d_clip(y, p->lo, p->hi));
                }
                p->o += q < 3 ? p->o_step : p->o_back;
            }
            p->kappa += 4;
            p->lambda += 4;
        } while (--p->groups > 0);
        if (--p->blocks == 0)
            return;
        p->groups = p->blocks == 1 ? p->groups_last : p->groups_full;
        p->x += p->x_next;
        p->o += p->o_next;
        p->w = p->w0;
        p->kappa = p->kappa0;
        p->lambda = p->lambda0;
    }
}
#define D2D_CONV4X4_DEFINE(name, sgn, lo0)                                               \
    static void name(d2d_conv4x4_t *p) { d2d_conv4x4_c(p, sgn, lo0); }
#endif

/* D2D_HWLOOP_CONV3X4(rows, words, xj, sgn, x0, x1, x2, x3, w0, w1, w2, a00, a01, a02, a03, a10, ..., a23):
 * D2D_HWLOOP_CONV4X3 for 3 output channels x 4 pixels (the last channel group of a conv whose
 * out_c % 4 == 3, e.g. the FCNN's 3-channel head): a<c><p> = the sum over `rows` segments of
 * `words` words of sdot(word of x<p>, word of w<c>), with the same pointer rules (x1..x3 and
 * w1, w2 read at their fixed distance from x0 and w0; all 4-byte aligned; accumulators start
 * from 0). The same 7 loads and 12 pv.sdot* a word as CONV4X3 (4 activation words, 3 weight
 * words: no wasted 4th weight row), every word loaded 4 or more instructions before its first
 * use; the rows register is reused for the 4th activation word once the outer lp.setup has
 * read it. */
#if defined(D2D_XPULP_IMPL_INSN)
#define D2D_XPULP_CONV3X4_ASM(f7, ROWS_, WORDS_, XJ_, X0_, X1_, X2_, X3_, W0_, W1_, W2_, A00_, A01_, A02_, \
                              A03_, A10_, A11_, A12_, A13_, A20_, A21_, A22_, A23_)       \
    do {                                                                                 \
        const uint8_t *xp_ = (const uint8_t *)(X0_);                                     \
        const int8_t *wp_ = (const int8_t *)(W0_);                                       \
        const int32_t dx1_ = (int32_t)((const uint8_t *)(X1_) - xp_) - 4;                 \
        const int32_t dx2_ = (int32_t)((const uint8_t *)(X2_) - xp_) - 4;                 \
        const int32_t dx3_ = (int32_t)((const uint8_t *)(X3_) - xp_) - 4;                 \
        const int32_t dw1_ = (int32_t)((const int8_t *)(W1_) - wp_) - 4;                  \
        const int32_t dw2_ = (int32_t)((const int8_t *)(W2_) - wp_) - 4;                  \
        int32_t rows_ = (ROWS_);                                                         \
        uint32_t xa_, xb_, xc_, wa_, wb_;                                                \
        __asm__ volatile(".option push\n\t.option norvc\n\t"                             \
                         "li %[a00], 0\n\tli %[a01], 0\n\tli %[a02], 0\n\tli %[a03], 0\n\t" \
                         "li %[a10], 0\n\tli %[a11], 0\n\tli %[a12], 0\n\tli %[a13], 0\n\t" \
                         "li %[a20], 0\n\tli %[a21], 0\n\tli %[a22], 0\n\tli %[a23], 0\n\t" \
                         ".insn i 0x7b, 4, x1, %[rows], 42\n\t"                          \
                         ".insn i 0x7b, 4, x0, %[words], 38\n\t"                         \
                         ".insn i 0x0b, 2, %[wa], %[w0], 4\n\t"                          \
                         ".insn i 0x0b, 2, %[xa], %[x0], 4\n\t"                          \
                         ".insn r 0x03, 7, 0x10, %[xb], %[x0], %[dx1]\n\t"               \
                         ".insn r 0x03, 7, 0x10, %[xc], %[x0], %[dx2]\n\t"               \
                         ".insn r 0x03, 7, 0x10, %[rows], %[x0], %[dx3]\n\t"             \
                         ".insn r 0x03, 7, 0x10, %[wb], %[w0], %[dw1]\n\t"               \
                         ".insn r 0x57, 1, " f7 ", %[a00], %[xa], %[wa]\n\t"             \
                         ".insn r 0x57, 1, " f7 ", %[a01], %[xb], %[wa]\n\t"             \
                         ".insn r 0x57, 1, " f7 ", %[a02], %[xc], %[wa]\n\t"             \
                         ".insn r 0x57, 1, " f7 ", %[a03], %[rows], %[wa]\n\t"           \
                         ".insn r 0x03, 7, 0x10, %[wa], %[w0], %[dw2]\n\t"               \
                         ".insn r 0x57, 1, " f7 ", %[a10], %[xa], %[wb]\n\t"             \
                         ".insn r 0x57, 1, " f7 ", %[a11], %[xb], %[wb]\n\t"             \
                         ".insn r 0x57, 1, " f7 ", %[a12], %[xc], %[wb]\n\t"             \
                         ".insn r 0x57, 1, " f7 ", %[a13], %[rows], %[wb]\n\t"           \
                         ".insn r 0x57, 1, " f7 ", %[a20], %[xa], %[wa]\n\t"             \
                         ".insn r 0x57, 1, " f7 ", %[a21], %[xb], %[wa]\n\t"             \
                         ".insn r 0x57, 1, " f7 ", %[a22], %[xc], %[wa]\n\t"             \
                         ".insn r 0x57, 1, " f7 ", %[a23], %[rows], %[wa]\n\t"           \
                         "add %[x0], %[x0], %[xj]\n\t"                                   \
                         ".option pop"                                                   \
                         : [a00] "=&r"(A00_), [a01] "=&r"(A01_), [a02] "=&r"(A02_), [a03] "=&r"(A03_), \
                           [a10] "=&r"(A10_), [a11] "=&r"(A11_), [a12] "=&r"(A12_), [a13] "=&r"(A13_), \
                           [a20] "=&r"(A20_), [a21] "=&r"(A21_), [a22] "=&r"(A22_), [a23] "=&r"(A23_), \
                           [x0] "+r"(xp_), [w0] "+r"(wp_), [rows] "+r"(rows_), [xa] "=&r"(xa_), \
                           [xb] "=&r"(xb_), [xc] "=&r"(xc_), [wa] "=&r"(wa_), [wb] "=&r"(wb_) \
                         : [words] "r"(WORDS_), [xj] "r"(XJ_), [dx1] "r"(dx1_), [dx2] "r"(dx2_), \
                           [dx3] "r"(dx3_), [dw1] "r"(dw1_), [dw2] "r"(dw2_)              \
                         : "memory");                                                    \
    } while (0)
#define D2D_HWLOOP_CONV3X4(rows, words, xj, sgn, ...)                                    \
    do {                                                                                 \
        if (sgn)                                                                         \
            D2D_XPULP_CONV3X4_ASM("0x5c", rows, words, xj, __VA_ARGS__);                 \
        else                                                                             \
            D2D_XPULP_CONV3X4_ASM("0x54", rows, words, xj, __VA_ARGS__);                 \
    } while (0)
#else
#define D2D_HWLOOP_CONV3X4(rows, words, xj, sgn, x0, x1, x2, x3, w0, w1, w2, a00, a01, a02, a03, a10, a11, \
                           a12, a13, a20, a21, a22, a23)                                 \
    do {                                                                                 \
        const uint8_t *p0_ = (const uint8_t *)(x0), *p1_ = (const uint8_t *)(x1);        \
        const uint8_t *p2_ = (const uint8_t *)(x2), *p3_ = (const uint8_t *)(x3);        \
        const int8_t *v0_ = (const int8_t *)(w0), *v1_ = (const int8_t *)(w1);           \
        const int8_t *v2_ = (const int8_t *)(w2);                                        \
        a00 = a01 = a02 = a03 = a10 = a11 = a12 = a13 = a20 = a21 = a22 = a23 = 0;        \
        for (int32_t r_ = 0; r_ < (int32_t)(rows); r_++) {                               \
            for (int32_t it_ = 0; it_ < (int32_t)(words); it_++) {                       \
                uint32_t xa_, xb_, xc_, xd_, wv_;                                        \
                D2D_LW_POSTINC(xa_, p0_); D2D_LW_POSTINC(xb_, p1_); D2D_LW_POSTINC(xc_, p2_); \
                D2D_LW_POSTINC(xd_, p3_);                                                \
                D2D_LW_POSTINC(wv_, v0_);                                                \
                a00 = D2D_XPULP_SDOT_(sgn, a00, xa_, wv_); a01 = D2D_XPULP_SDOT_(sgn, a01, xb_, wv_); \
                a02 = D2D_XPULP_SDOT_(sgn, a02, xc_, wv_); a03 = D2D_XPULP_SDOT_(sgn, a03, xd_, wv_); \
                D2D_LW_POSTINC(wv_, v1_);                                                \
                a10 = D2D_XPULP_SDOT_(sgn, a10, xa_, wv_); a11 = D2D_XPULP_SDOT_(sgn, a11, xb_, wv_); \
                a12 = D2D_XPULP_SDOT_(sgn, a12, xc_, wv_); a13 = D2D_XPULP_SDOT_(sgn, a13, xd_, wv_); \
                D2D_LW_POSTINC(wv_, v2_);                                                \
                a20 = D2D_XPULP_SDOT_(sgn, a20, xa_, wv_); a21 = D2D_XPULP_SDOT_(sgn, a21, xb_, wv_); \
                a22 = D2D_XPULP_SDOT_(sgn, a22, xc_, wv_); a23 = D2D_XPULP_SDOT_(sgn, a23, xd_, wv_); \
            }                                                                            \
            p0_ += (xj); p1_ += (xj); p2_ += (xj); p3_ += (xj);                          \
        }                                                                                \
    } while (0)
#endif

/* The single-input-channel 3x3 conv's loops (conv1). A channel's record is D2D_C1_RECORD_WORDS
 * 4-byte-aligned words: w0, w1, w2 (its weight rows 0..2 packed as 3 int8 lanes + a zero lane
 * 3), kappa, lambda, then w0 << 8, w1 << 8, w2 << 8 (the same rows moved up one lane: zero
 * lane 0). Pixels go in pairs: the pair whose first window starts at input column q reads,
 * per window row, one word x whose lane j is that row's column q + j (3 words: x0..x2, activation
 * lanes, int8 if sgn else uint8); its first pixel is sum_i dot(x_i, w_i), its second
 * sum_i dot(x_i, w_i << 8). Both are requantized as ir.py states,
 *     clamp((kappa * acc + lambda) >> shift, lo, hi),
 * and stored as bytes; lo0: lo is 0 (one p.clipu instead of p.max + p.min).
 *
 * D2D_HWLOOP_C1X8(n, sgn, lo0, rec, p0, p1, p2, o, os, shift, lo, hi): n >= 1 iterations, one
 * per output channel, of 4 pairs = 8 consecutive pixels; pI: window row I's pointer at the
 * first pair's column, pair t's word of row I is the (unaligned) word at pI + 2t (read before
 * the loop); the outputs of pixel p at o + p * os (os: the output pixel stride, bytes); rec
 * advanced by one record and o by 1 byte per iteration. On Debian GCC: 12 lw, then one
 * hardware loop of 8 p.lw (the 5 words first, the 3 moved rows into the registers of the first
 * 3 once the even pixels are done with them), 24 dot products (pv.dotusp.b / pv.dotsp.b start each sum: no zeroing), 8 mul, 8 p.addN
 * (add + arithmetic shift by a register), the clamps and 8 p.sb with register post-increment
 * (pixels 0, 2, 4, 6, 1, 3, 5, 7: steps 2 os, 2 os, 2 os, -5 os, 2 os, 2 os, 2 os, 1 - 7 os).
 * No load is used by the instruction after it.
 *
 * D2D_HWLOOP_C1X12(n, sgn, lo0, rec, p0, p1, p2, p3, p4, o, os, rs, shift, lo, hi): the same for
 * 3 output rows x 2 pairs (4 pixels) on 5 input rows, pI pointing at input row I's first pair's
 * window column (its 2 words at pI and pI + 2, read before the loop): output row j (0..2) takes
 * window rows j..j+2; pixel p of row j at o + j * rs + p * os (rs: the output row stride,
 * bytes). On Debian GCC: 10 lw, then one hardware loop of 8 p.lw, 36 dot products, 12 requants
 * and 12 p.sb (steps 2 os, rs - 2 os, ..., -2 rs - os between the halves, 1 - 2 rs - 3 os at
 * the end): 92 instructions per channel for 12 outputs.
 *
 * D2D_HWLOOP_C1X2(n, sgn, lo0, rec, xa, xb, o0, o1, shift, lo, hi): one pair, with its two
 * pixels' words given apart: the first pixel sum_i dot(xa[i], w_i) at o0, the second
 * sum_i dot(xb[i], w_i << 8) at o1, both advanced by 1 byte per channel (a pair: xb = xa; a
 * single last pixel: xb = xa << 8, o1 = o0). On Debian GCC: 8 p.lw, 6 dot products, 2 requants
 * and 2 p.sb post-increment per channel. */
#define D2D_C1_RECORD_WORDS 8
#if defined(D2D_XPULP_IMPL_INSN)
/* pv.dotusp.b / pv.dotsp.b rd, rs1, rs2 (no accumulation): funct7 1000100 / 1001100;
 * p.addN rd, rs1, rs2: rd = (rd + rs1) >>a rs2[4:0], 0100000 rs2 rs1 010 rd 1011011;
 * p.sb rs2, rs3(rs1!): 0000000 rs2 rs1 100 rs3 0101011 (store at rs1, then rs1 += rs3);
 * p.sb rs2, 1(rs1!): imm rs2 rs1 000 imm 0101011. */
/* the clamp: p.clipu rd, rs1, rs2 ([0, rs2]); p.max / p.min */
#define D2D_XPULP_C1_CLIPU                                                               \
    ".insn r 0x33, 6, 0x0a, %[sa], %[sa], %[hi]\n\t"                                     \
    ".insn r 0x33, 6, 0x0a, %[sb], %[sb], %[hi]\n\t"
#define D2D_XPULP_C1_MAXMIN                                                              \
    ".insn r 0x33, 6, 0x02, %[sa], %[sa], %[lo]\n\t"                                     \
    ".insn r 0x33, 6, 0x02, %[sb], %[sb], %[lo]\n\t"                                     \
    ".insn r 0x33, 4, 0x02, %[sa], %[sa], %[hi]\n\t"                                     \
    ".insn r 0x33, 4, 0x02, %[sb], %[sb], %[hi]\n\t"
#define D2D_XPULP_LO_OPERAND(lo) , [lo] "r"(lo)
/* sa, sb = kappa * sa, kappa * sb, then (+ lambda) >> shift, clamped */
#define D2D_XPULP_C1_REQUANT2(clamp)                                                     \
    "mul %[sa], %[sa], %[k]\n\t"                                                         \
    "mul %[sb], %[sb], %[k]\n\t"                                                         \
    ".insn r 0x5b, 2, 0x20, %[sa], %[l], %[sh]\n\t"                                      \
    ".insn r 0x5b, 2, 0x20, %[sb], %[l], %[sh]\n\t"                                      \
    clamp
/* two pixels of pairs P and Q with the weight rows in wa, wb, wc; LOADA/B/C: an instruction
 * placed after the last use of wa / wb / wc (or nothing) */
#define D2D_XPULP_C1X8_HALF(dot, sdot, clamp, P, Q, LOADA, LOADB, LOADC)                 \
    ".insn r 0x57, 1, " dot ", %[sa], %[x" P "0], %[wa]\n\t"                             \
    ".insn r 0x57, 1, " dot ", %[sb], %[x" Q "0], %[wa]\n\t"                             \
    LOADA                                                                                \
    ".insn r 0x57, 1, " sdot ", %[sa], %[x" P "1], %[wb]\n\t"                            \
    ".insn r 0x57, 1, " sdot ", %[sb], %[x" Q "1], %[wb]\n\t"                            \
    LOADB                                                                                \
    ".insn r 0x57, 1, " sdot ", %[sa], %[x" P "2], %[wc]\n\t"                            \
    ".insn r 0x57, 1, " sdot ", %[sb], %[x" Q "2], %[wc]\n\t"                            \
    LOADC                                                                                \
    D2D_XPULP_C1_REQUANT2(clamp)
#define D2D_XPULP_C1_LD(r) ".insn i 0x0b, 2, %[" r "], %[rec], 4\n\t"
/* window row I's 4 pair words (columns 0..3, 2..5, 4..7, 6..9 from its pointer pI) */
#define D2D_XPULP_C1_WORDS(I)                                                            \
    "lw %[x0" I "], 0(%[p" I "])\n\t"                                                    \
    "lw %[x1" I "], 2(%[p" I "])\n\t"                                                    \
    "lw %[x2" I "], 4(%[p" I "])\n\t"                                                    \
    "lw %[x3" I "], 6(%[p" I "])\n\t"
#define D2D_XPULP_C1_SB(v, step) ".insn r 0x2b, 4, 0, %[" step "], %[o], %[" v "]\n\t"
#define D2D_XPULP_C1X8_ASM(dot, sdot, clamp, body, N_, REC_, P0_, P1_, P2_, O_, OS_, SH_, LO_, HI_) \
    do {                                                                                 \
        uint32_t wa_, wb_, wc_, k_, l_, x00_, x01_, x02_, x10_, x11_, x12_, x20_, x21_, x22_, \
            x30_, x31_, x32_;                                                            \
        int32_t sa_, sb_;                                                                \
        const int32_t s2_ = 2 * (OS_), s5_ = -5 * (OS_), s7_ = 1 - 7 * (OS_);            \
        __asm__(D2D_XPULP_C1_WORDS("0") D2D_XPULP_C1_WORDS("1") D2D_XPULP_C1_WORDS("2")  \
                : [x00] "=&r"(x00_), [x01] "=&r"(x01_), [x02] "=&r"(x02_), [x10] "=&r"(x10_), \
                  [x11] "=&r"(x11_), [x12] "=&r"(x12_), [x20] "=&r"(x20_), [x21] "=&r"(x21_), \
                  [x22] "=&r"(x22_), [x30] "=&r"(x30_), [x31] "=&r"(x31_), [x32] "=&r"(x32_) \
                : [p0] "r"(P0_), [p1] "r"(P1_), [p2] "r"(P2_), "m"(*(const uint8_t(*)[10])(P0_)), \
                  "m"(*(const uint8_t(*)[10])(P1_)), "m"(*(const uint8_t(*)[10])(P2_)));       \
        __asm__ volatile(".option push\n\t.option norvc\n\t"                             \
                         ".insn i 0x7b, 4, x0, %[cnt], " body "\n\t"                     \
                         D2D_XPULP_C1_LD("wa") D2D_XPULP_C1_LD("wb") D2D_XPULP_C1_LD("wc") \
                         D2D_XPULP_C1_LD("k") D2D_XPULP_C1_LD("l")                       \
                         D2D_XPULP_C1X8_HALF(dot, sdot, clamp, "0", "1", "", "", "")      \
                         D2D_XPULP_C1_SB("sa", "s2") D2D_XPULP_C1_SB("sb", "s2")         \
                         D2D_XPULP_C1X8_HALF(dot, sdot, clamp, "2", "3", D2D_XPULP_C1_LD("wa"), \
                                             D2D_XPULP_C1_LD("wb"), D2D_XPULP_C1_LD("wc")) \
                         D2D_XPULP_C1_SB("sa", "s2") D2D_XPULP_C1_SB("sb", "s5")         \
                         D2D_XPULP_C1X8_HALF(dot, sdot, clamp, "0", "1", "", "", "")     \
                         D2D_XPULP_C1_SB("sa", "s2") D2D_XPULP_C1_SB("sb", "s2")         \
                         D2D_XPULP_C1X8_HALF(dot, sdot, clamp, "2", "3", "", "", "")     \
                         D2D_XPULP_C1_SB("sa", "s2") D2D_XPULP_C1_SB("sb", "s7")         \
                         ".option pop"                                                   \
                         : [rec] "+r"(REC_), [o] "+r"(O_), [wa] "=&r"(wa_), [wb] "=&r"(wb_), \
                           [wc] "=&r"(wc_), [k] "=&r"(k_), [l] "=&r"(l_), [sa] "=&r"(sa_), \
                           [sb] "=&r"(sb_)                                               \
                         : [cnt] "r"(N_), [x00] "r"(x00_), [x01] "r"(x01_), [x02] "r"(x02_),  \
                           [x10] "r"(x10_), [x11] "r"(x11_), [x12] "r"(x12_), [x20] "r"(x20_),  \
                           [x21] "r"(x21_), [x22] "r"(x22_), [x30] "r"(x30_), [x31] "r"(x31_),  \
                           [x32] "r"(x32_), [s2] "r"(s2_), [s5] "r"(s5_), [s7] "r"(s7_),     \
                           [sh] "r"(SH_), [hi] "r"(HI_) LO_                               \
                         : "memory");                                                    \
    } while (0)
/* lp.setup uimm = 2 x the body's instruction count: 128 (64) with p.clipu, 144 (72) with p.max + p.min */
#define D2D_HWLOOP_C1X8(n, sgn, lo0, rec, p0, p1, p2, o, os, shift, lo, hi)             \
    do {                                                                                 \
        if (sgn && lo0)                                                                  \
            D2D_XPULP_C1X8_ASM("0x4c", "0x5c", D2D_XPULP_C1_CLIPU, "128", n, rec, p0, p1, p2, o, os, shift, , hi); \
        else if (sgn)                                                                    \
            D2D_XPULP_C1X8_ASM("0x4c", "0x5c", D2D_XPULP_C1_MAXMIN, "144", n, rec, p0, p1, p2, o, os, shift, \
                               D2D_XPULP_LO_OPERAND(lo), hi);                            \
        else if (lo0)                                                                    \
            D2D_XPULP_C1X8_ASM("0x44", "0x54", D2D_XPULP_C1_CLIPU, "128", n, rec, p0, p1, p2, o, os, shift, , hi); \
        else                                                                             \
            D2D_XPULP_C1X8_ASM("0x44", "0x54", D2D_XPULP_C1_MAXMIN, "144", n, rec, p0, p1, p2, o, os, shift, \
                               D2D_XPULP_LO_OPERAND(lo), hi);                            \
    } while (0)
/* three output rows: rows J..J+2 of the 5 input rows' pair words, stores of pairs 0 and 1 with
 * steps SA and SB; LOADA/B/C as in D2D_XPULP_C1X8_HALF */
#define D2D_XPULP_C1X12_ROW(dot, sdot, clamp, J0, J1, J2, LOADA, LOADB, LOADC, SA, SB)    \
    ".insn r 0x57, 1, " dot ", %[sa], %[x0" J0 "], %[wa]\n\t"                             \
    ".insn r 0x57, 1, " dot ", %[sb], %[x1" J0 "], %[wa]\n\t"                             \
    LOADA                                                                                \
    ".insn r 0x57, 1, " sdot ", %[sa], %[x0" J1 "], %[wb]\n\t"                            \
    ".insn r 0x57, 1, " sdot ", %[sb], %[x1" J1 "], %[wb]\n\t"                            \
    LOADB                                                                                \
    ".insn r 0x57, 1, " sdot ", %[sa], %[x0" J2 "], %[wc]\n\t"                            \
    ".insn r 0x57, 1, " sdot ", %[sb], %[x1" J2 "], %[wc]\n\t"                            \
    LOADC                                                                                \
    D2D_XPULP_C1_REQUANT2(clamp)                                                         \
    D2D_XPULP_C1_SB("sa", SA) D2D_XPULP_C1_SB("sb", SB)
/* window row I's 2 pair words (columns 0..3, 2..5 from its pointer pI) */
#define D2D_XPULP_C1_WORDS2(I)                                                           \
    "lw %[x0" I "], 0(%[p" I "])\n\t"                                                    \
    "lw %[x1" I "], 2(%[p" I "])\n\t"
#define D2D_XPULP_C1X12_ASM(dot, sdot, clamp, body, N_, REC_, P0_, P1_, P2_, P3_, P4_, O_, OS_, RS_, SH_, LO_, HI_) \
    do {                                                                                 \
        uint32_t wa_, wb_, wc_, k_, l_, x00_, x01_, x02_, x03_, x04_, x10_, x11_, x12_, x13_, x14_; \
        int32_t sa_, sb_;                                                                \
        const int32_t s2_ = 2 * (OS_), sr_ = (RS_) - 2 * (OS_), su_ = -2 * (RS_) - (OS_); \
        const int32_t sn_ = 1 - 2 * (RS_) - 3 * (OS_);                                   \
        __asm__(D2D_XPULP_C1_WORDS2("0") D2D_XPULP_C1_WORDS2("1") D2D_XPULP_C1_WORDS2("2") \
                D2D_XPULP_C1_WORDS2("3") D2D_XPULP_C1_WORDS2("4")                          \
                : [x00] "=&r"(x00_), [x01] "=&r"(x01_), [x02] "=&r"(x02_), [x03] "=&r"(x03_), \
                  [x04] "=&r"(x04_), [x10] "=&r"(x10_), [x11] "=&r"(x11_), [x12] "=&r"(x12_), \
                  [x13] "=&r"(x13_), [x14] "=&r"(x14_)                                   \
                : [p0] "r"(P0_), [p1] "r"(P1_), [p2] "r"(P2_), [p3] "r"(P3_), [p4] "r"(P4_),   \
                  "m"(*(const uint8_t(*)[6])(P0_)), "m"(*(const uint8_t(*)[6])(P1_)),          \
                  "m"(*(const uint8_t(*)[6])(P2_)), "m"(*(const uint8_t(*)[6])(P3_)),          \
                  "m"(*(const uint8_t(*)[6])(P4_)));                                       \
        __asm__ volatile(".option push\n\t.option norvc\n\t"                             \
                         ".insn i 0x7b, 4, x0, %[cnt], " body "\n\t"                     \
                         D2D_XPULP_C1_LD("wa") D2D_XPULP_C1_LD("wb") D2D_XPULP_C1_LD("wc") \
                         D2D_XPULP_C1_LD("k") D2D_XPULP_C1_LD("l")                       \
                         D2D_XPULP_C1X12_ROW(dot, sdot, clamp, "0", "1", "2", "", "", "", "s2", "sr") \
                         D2D_XPULP_C1X12_ROW(dot, sdot, clamp, "1", "2", "3", "", "", "", "s2", "sr") \
                         D2D_XPULP_C1X12_ROW(dot, sdot, clamp, "2", "3", "4", D2D_XPULP_C1_LD("wa"), \
                                             D2D_XPULP_C1_LD("wb"), D2D_XPULP_C1_LD("wc"), "s2", "su") \
                         D2D_XPULP_C1X12_ROW(dot, sdot, clamp, "0", "1", "2", "", "", "", "s2", "sr") \
                         D2D_XPULP_C1X12_ROW(dot, sdot, clamp, "1", "2", "3", "", "", "", "s2", "sr") \
                         D2D_XPULP_C1X12_ROW(dot, sdot, clamp, "2", "3", "4", "", "", "", "s2", "sn") \
                         ".option pop"                                                   \
                         : [rec] "+r"(REC_), [o] "+r"(O_), [wa] "=&r"(wa_), [wb] "=&r"(wb_), \
                           [wc] "=&r"(wc_), [k] "=&r"(k_), [l] "=&r"(l_), [sa] "=&r"(sa_), \
                           [sb] "=&r"(sb_)                                               \
                         : [cnt] "r"(N_), [x00] "r"(x00_), [x01] "r"(x01_), [x02] "r"(x02_),  \
                           [x03] "r"(x03_), [x04] "r"(x04_), [x10] "r"(x10_), [x11] "r"(x11_), \
                           [x12] "r"(x12_), [x13] "r"(x13_), [x14] "r"(x14_), [s2] "r"(s2_),  \
                           [sr] "r"(sr_), [su] "r"(su_), [sn] "r"(sn_), [sh] "r"(SH_),       \
                           [hi] "r"(HI_) LO_                                             \
                         : "memory");                                                    \
    } while (0)
/* lp.setup uimm = 2 x the body's instruction count: 184 (92) with p.clipu, 208 (104) with p.max + p.min */
#define D2D_HWLOOP_C1X12(n, sgn, lo0, rec, p0, p1, p2, p3, p4, o, os, rs, shift, lo, hi) \
    do {                                                                                 \
        if (sgn && lo0)                                                                  \
            D2D_XPULP_C1X12_ASM("0x4c", "0x5c", D2D_XPULP_C1_CLIPU, "184", n, rec, p0, p1, p2, p3, p4, o, os, rs, shift, , hi); \
        else if (sgn)                                                                    \
            D2D_XPULP_C1X12_ASM("0x4c", "0x5c", D2D_XPULP_C1_MAXMIN, "208", n, rec, p0, p1, p2, p3, p4, o, os, rs, shift, \
                                D2D_XPULP_LO_OPERAND(lo), hi);                           \
        else if (lo0)                                                                    \
            D2D_XPULP_C1X12_ASM("0x44", "0x54", D2D_XPULP_C1_CLIPU, "184", n, rec, p0, p1, p2, p3, p4, o, os, rs, shift, , hi); \
        else                                                                             \
            D2D_XPULP_C1X12_ASM("0x44", "0x54", D2D_XPULP_C1_MAXMIN, "208", n, rec, p0, p1, p2, p3, p4, o, os, rs, shift, \
                                D2D_XPULP_LO_OPERAND(lo), hi);                           \
    } while (0)
#define D2D_XPULP_C1X2_ASM(dot, sdot, clamp, body, N_, REC_, XA_, XB_, O0_, O1_, SH_, LO_, HI_) \
    do {                                                                                 \
        uint32_t wa_, wb_, wc_, k_, l_;                                                  \
        int32_t sa_, sb_;                                                                \
        __asm__ volatile(".option push\n\t.option norvc\n\t"                             \
                         ".insn i 0x7b, 4, x0, %[cnt], " body "\n\t"                     \
                         D2D_XPULP_C1_LD("wa") D2D_XPULP_C1_LD("wb") D2D_XPULP_C1_LD("wc") \
                         D2D_XPULP_C1_LD("k") D2D_XPULP_C1_LD("l")                       \
                         ".insn r 0x57, 1, " dot ", %[sa], %[a0], %[wa]\n\t"             \
                         D2D_XPULP_C1_LD("wa")                                           \
                         ".insn r 0x57, 1, " sdot ", %[sa], %[a1], %[wb]\n\t"            \
                         D2D_XPULP_C1_LD("wb")                                           \
                         ".insn r 0x57, 1, " sdot ", %[sa], %[a2], %[wc]\n\t"            \
                         D2D_XPULP_C1_LD("wc")                                           \
                         ".insn r 0x57, 1, " dot ", %[sb], %[b0], %[wa]\n\t"             \
                         ".insn r 0x57, 1, " sdot ", %[sb], %[b1], %[wb]\n\t"            \
                         ".insn r 0x57, 1, " sdot ", %[sb], %[b2], %[wc]\n\t"            \
                         D2D_XPULP_C1_REQUANT2(clamp)                                    \
                         ".insn s 0x2b, 0, %[sa], 1(%[o0])\n\t"                          \
                         ".insn s 0x2b, 0, %[sb], 1(%[o1])\n\t"                          \
                         ".option pop"                                                   \
                         : [rec] "+r"(REC_), [o0] "+r"(O0_), [o1] "+r"(O1_), [wa] "=&r"(wa_), \
                           [wb] "=&r"(wb_), [wc] "=&r"(wc_), [k] "=&r"(k_), [l] "=&r"(l_),  \
                           [sa] "=&r"(sa_), [sb] "=&r"(sb_)                              \
                         : [cnt] "r"(N_), [a0] "r"((XA_)[0]), [a1] "r"((XA_)[1]), [a2] "r"((XA_)[2]), \
                           [b0] "r"((XB_)[0]), [b1] "r"((XB_)[1]), [b2] "r"((XB_)[2]),     \
                           [sh] "r"(SH_), [hi] "r"(HI_) LO_                               \
                         : "memory");                                                    \
    } while (0)
/* lp.setup uimm = 2 x the body's instruction count: 44 (22) with p.clipu, 48 (24) with p.max + p.min */
#define D2D_HWLOOP_C1X2(n, sgn, lo0, rec, xa, xb, o0, o1, shift, lo, hi)                 \
    do {                                                                                 \
        if (sgn && lo0)                                                                  \
            D2D_XPULP_C1X2_ASM("0x4c", "0x5c", D2D_XPULP_C1_CLIPU, "44", n, rec, xa, xb, o0, o1, shift, , hi); \
        else if (sgn)                                                                    \
            D2D_XPULP_C1X2_ASM("0x4c", "0x5c", D2D_XPULP_C1_MAXMIN, "48", n, rec, xa, xb, o0, o1, shift, \
                               D2D_XPULP_LO_OPERAND(lo), hi);                            \
        else if (lo0)                                                                    \
            D2D_XPULP_C1X2_ASM("0x44", "0x54", D2D_XPULP_C1_CLIPU, "44", n, rec, xa, xb, o0, o1, shift, , hi); \
        else                                                                             \
            D2D_XPULP_C1X2_ASM("0x44", "0x54", D2D_XPULP_C1_MAXMIN, "48", n, rec, xa, xb, o0, o1, shift, \
                               D2D_XPULP_LO_OPERAND(lo), hi);                            \
    } while (0)
#else
/* the pair's pixel with words x (x_i against the record's rows r[0..2] or, moved, r[5..7]) */
#define D2D_C1_PIXEL_(sgn, lo0, r_, m_, x, shift, lo, hi)                                \
    d2d_c1_requant_((sgn) ? d2d_sdotsp4(d2d_sdotsp4(d2d_sdotsp4(0, (x)[0], (r_)[m_]), (x)[1], (r_)[m_ + 1]), \
                                        (x)[2], (r_)[m_ + 2])                            \
                          : d2d_sdotusp4(d2d_sdotusp4(d2d_sdotusp4(0, (x)[0], (r_)[m_]), (x)[1], (r_)[m_ + 1]), \
                                         (x)[2], (r_)[m_ + 2]),                          \
                    (int32_t)(r_)[3], (int32_t)(r_)[4], (lo0), (shift), (lo), (hi))
D2D_XPULP_INLINE uint8_t d2d_c1_requant_(int32_t acc, int32_t kappa, int32_t lambda, int lo0, int32_t shift,
                                         int32_t lo, int32_t hi)
{
    const int32_t v = d2d_add_sra(kappa * acc, lambda, shift);
    return (uint8_t)(lo0 ? d2d_clipu_r(v, hi) : d2d_clip(v, lo, hi));
}
#define D2D_HWLOOP_C1X8(n, sgn, lo0, rec, p0, p1, p2, o, os, shift, lo, hi)             \
    do {                                                                                 \
        for (int32_t it_ = 0; it_ < (int32_t)(n); it_++) {                               \
            const uint32_t *r_ = (const uint32_t *)(const void *)(rec);                  \
            for (int32_t t_ = 0; t_ < 4; t_++) {                                         \
                const uint32_t x_[3] = {d2d_lw_unaligned((const uint8_t *)(p0) + 2 * t_),   \
                                        d2d_lw_unaligned((const uint8_t *)(p1) + 2 * t_),   \
                                        d2d_lw_unaligned((const uint8_t *)(p2) + 2 * t_)};  \
                (o)[2 * t_ * (os)] = D2D_C1_PIXEL_(sgn, lo0, r_, 0, x_, shift, lo, hi);      \
                (o)[(2 * t_ + 1) * (os)] = D2D_C1_PIXEL_(sgn, lo0, r_, 5, x_, shift, lo, hi); \
            }                                                                            \
            (rec) += D2D_C1_RECORD_WORDS;                                                \
            (o)++;                                                                       \
        }                                                                                \
    } while (0)
#define D2D_HWLOOP_C1X12(n, sgn, lo0, rec, p0, p1, p2, p3, p4, o, os, rs, shift, lo, hi) \
    do {                                                                                 \
        for (int32_t it_ = 0; it_ < (int32_t)(n); it_++) {                               \
            const uint32_t *r_ = (const uint32_t *)(const void *)(rec);                  \
            const uint8_t *const p_[5] = {(p0), (p1), (p2), (p3), (p4)};                 \
            for (int32_t j_ = 0; j_ < 3; j_++)                                           \
                for (int32_t t_ = 0; t_ < 2; t_++) {                                     \
                    const uint32_t x_[3] = {d2d_lw_unaligned(p_[j_] + 2 * t_),            \
                                            d2d_lw_unaligned(p_[j_ + 1] + 2 * t_),        \
                                            d2d_lw_unaligned(p_[j_ + 2] + 2 * t_)};       \
                    (o)[j_ * (rs) + 2 * t_ * (os)] = D2D_C1_PIXEL_(sgn, lo0, r_, 0, x_, shift, lo, hi); \
                    (o)[j_ * (rs) + (2 * t_ + 1) * (os)] = D2D_C1_PIXEL_(sgn, lo0, r_, 5, x_, shift, lo, hi); \
                }                                                                        \
            (rec) += D2D_C1_RECORD_WORDS;                                                \
            (o)++;                                                                       \
        }                                                                                \
    } while (0)
#define D2D_HWLOOP_C1X2(n, sgn, lo0, rec, xa, xb, o0, o1, shift, lo, hi)                 \
    do {                                                                                 \
        for (int32_t it_ = 0; it_ < (int32_t)(n); it_++) {                               \
            const uint32_t *r_ = (const uint32_t *)(const void *)(rec);                  \
            *(o0)++ = D2D_C1_PIXEL_(sgn, lo0, r_, 0, xa, shift, lo, hi);                 \
            *(o1)++ = D2D_C1_PIXEL_(sgn, lo0, r_, 5, xb, shift, lo, hi);                 \
            (rec) += D2D_C1_RECORD_WORDS;                                                \
        }                                                                                \
    } while (0)
#endif

#endif /* D2D_XPULP_H */

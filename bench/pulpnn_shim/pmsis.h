/* pmsis.h -- OUR shim standing in for the GAP SDK's pmsis.h when PULP-NN's 32bit kernels
 * (../shared/third_party/pulp-nn, compiled from there, never copied) are built bare metal for
 * bench/bench_gvsoc.py: the team calls map onto d2d_runtime.h, the __builtin_pulp_* the
 * kernels use onto d2d_deploy/gap8_runtime/include/d2d_xpulp.h (.insn under Debian's GCC), the rest onto
 * plain C with the builtins' documented semantics (used only by kernels the bench does not run).
 * Build with -flax-vector-conversions: the PULP GCC builtins are lane-type agnostic. */
#ifndef D2D_PULPNN_SHIM_PMSIS_H
#define D2D_PULPNN_SHIM_PMSIS_H

#include <stdint.h>
#include <string.h>

#include "d2d_runtime.h"
#include "d2d_xpulp.h"

typedef signed char v4s __attribute__((vector_size(4)));
typedef unsigned char v4u __attribute__((vector_size(4)));

#define pi_core_id() d2d_core_id()
#define pi_cl_team_barrier(x) d2d_barrier()

static inline uint32_t d2d_shim_word(const void *v) { uint32_t w; memcpy(&w, v, 4); return w; }
static inline int32_t d2d_shim_sdotusp4(v4u a, v4s b, int32_t c) { return d2d_sdotusp4(c, d2d_shim_word(&a), d2d_shim_word(&b)); }
static inline int32_t d2d_shim_sdotsp4(v4s a, v4s b, int32_t c) { return d2d_sdotsp4(c, d2d_shim_word(&a), d2d_shim_word(&b)); }
#define __builtin_pulp_sdotusp4(a, b, c) d2d_shim_sdotusp4((a), (b), (c))
#define __builtin_pulp_sdotsp4(a, b, c) d2d_shim_sdotsp4((a), (b), (c))
#define __builtin_pulp_clipu_r(x, hi) d2d_clipu_r((x), (hi))
#define __builtin_pulp_clipu(x, lo, hi) d2d_clip((x), (lo), (hi))
#define __builtin_pulp_maxsi(a, b) ((a) > (b) ? (a) : (b))
#define __builtin_pulp_minsi(a, b) ((a) < (b) ? (a) : (b))
#define __builtin_pulp_fl1(x) (31 - __builtin_clz((unsigned)(x)))
#define __builtin_pulp_bextract(x, n, off) ((int32_t)((uint32_t)(x) << (32 - (n) - (off))) >> (32 - (n)))
#define __builtin_pulp_bextractu(x, n, off) (((uint32_t)(x) >> (off)) & ((1u << (n)) - 1u))
#define __builtin_pulp_pack4(a, b, c, d) ((v4s){(signed char)(a), (signed char)(b), (signed char)(c), (signed char)(d)})
static inline v4u d2d_shim_maxu4(v4u a, v4u b)
{
    v4u r;
    for (int i = 0; i < 4; i++)
        r[i] = a[i] > b[i] ? a[i] : b[i];
    return r;
}
#define __builtin_pulp_maxu4(a, b) d2d_shim_maxu4((a), (b))
#define __builtin_pulp_avg4(a, b) (((a) + (b)) >> 1)
#define __builtin_pulp_shuffleb(a, m) __builtin_shuffle((a), (m))

#endif

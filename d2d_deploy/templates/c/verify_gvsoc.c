/* verify_gvsoc.c -- GVSoC (bare-metal GAP8) harness for `d2d-deploy verify --backend gvsoc`.
 * Runs on cluster core 0 (d2d_gvsoc_main, called by runtime/backends/gvsoc). The frames are
 * in the ELF's .d2d_frames section, which d2d-deploy fills per run (objcopy
 * --update-section): "D2DFRM01", u32 n_frames, u32 frame_bytes, then the frames (HWC
 * uint8). Frame f is copied into camera buffer f % 2, as the camera would fill it.
 * Output, one line each, parsed by d2d_deploy/verify/gvsoc.py:
 *   "D2D L <layer> <hex of the layer's output bytes>"   after each layer
 *   "D2D P <layer> <total> <kernel> <dma wait> <forced waits> {<cycles> <instr> <ld stall>} x cores"
 *                                                         cluster cycles of core 0 over the layer,
 *                                                         of its forks, waiting in d2d_dma_wait;
 *                                                         then each core's forked-work counters
 *   "D2D S <core> <stack bytes used>"                     after the last frame
 *   "D2D END <n_frames>"
 */
#include <stdint.h>
#include <string.h>

#include "d2d_gvsoc.h"
#include "network.h"

#ifndef D2D_GVSOC_MAX_FRAMES
#error "build with -DD2D_GVSOC_MAX_FRAMES=n (Makefile.gvsoc)"
#endif

__attribute__((section(".d2d_frames"), used, aligned(4)))
const uint8_t d2d_gvsoc_frames[16 + D2D_GVSOC_MAX_FRAMES * D2D_INPUT_BYTES] = {'D', '2', 'D', 'F', 'R', 'M', '0', '1'};

static uint8_t arena[D2D_ARENA_BYTES] __attribute__((aligned(4)));
static uint32_t forced_before;

static uint32_t get_u32(const uint8_t *b)
{
    return (uint32_t)b[0] | ((uint32_t)b[1] << 8) | ((uint32_t)b[2] << 16) | ((uint32_t)b[3] << 24);
}

static void dump_layer(int layer, const uint8_t *out, uint32_t bytes)
{
    static const char hex[] = "0123456789abcdef";
    char buf[128];
    uint32_t i, n = 0;
    const d2d_layer_perf_t *p = &d2d_network_perf[layer];
    uint32_t forced = d2d_gvsoc_dma_forced_waits();
    d2d_print("D2D L %d ", layer);
    for (i = 0; i < bytes; i++) {
        buf[n++] = hex[out[i] >> 4];
        buf[n++] = hex[out[i] & 15u];
        if (n == sizeof buf) {
            d2d_gvsoc_write(buf, n);
            n = 0;
        }
    }
    d2d_gvsoc_write(buf, n);
    d2d_print("\nD2D P %d %u %u %u %u", layer, p->total, p->kernel, p->dma, forced - forced_before);
    forced_before = forced;
    for (i = 0; i < D2D_N_CORES; i++) {
        d2d_gvsoc_core_perf_t c = d2d_gvsoc_core_perf((int)i);
        d2d_print(" %u %u %u", c.cycles, c.instr, c.ld_stall);
    }
    d2d_print("\n");
    d2d_gvsoc_core_perf_reset();
}

int d2d_gvsoc_main(void)
{
    const uint8_t *hdr = d2d_gvsoc_frames;
    uint32_t n_frames, f;
    __asm__("" : "+r"(hdr)); /* the section's contents are replaced after linking: do not fold them */
    n_frames = get_u32(hdr + 8);
    int i;
    if (memcmp(hdr, "D2DFRM01", 8) != 0 || get_u32(hdr + 12) != D2D_INPUT_BYTES || n_frames > D2D_GVSOC_MAX_FRAMES) {
        d2d_print("verify_gvsoc: bad frames section (%u frames of %u B, room for %u of %u B)\n", n_frames,
                  get_u32(hdr + 12), (uint32_t)D2D_GVSOC_MAX_FRAMES, (uint32_t)D2D_INPUT_BYTES);
        return 1;
    }
    d2d_runtime_init();
    if (d2d_network_init(arena) != 0) {
        d2d_print("verify_gvsoc: cannot allocate L1\n");
        return 1;
    }
    d2d_network_layer_hook = dump_layer;
    d2d_gvsoc_core_perf_reset();
    for (f = 0; f < n_frames; f++) {
        uint8_t *frame = d2d_network_frame((int)(f & 1u));
        memcpy(frame, hdr + 16 + f * D2D_INPUT_BYTES, D2D_INPUT_BYTES);
        if (d2d_network_run(frame) != 0) {
            d2d_print("verify_gvsoc: network run failed (L1)\n");
            return 1;
        }
    }
    d2d_l1_deinit();
    for (i = 0; i < D2D_N_CORES; i++)
        d2d_print("D2D S %d %u %u\n", i, d2d_gvsoc_stack_used(i), d2d_gvsoc_stack_bytes(i));
    d2d_print("D2D END %u\n", n_frames);
    return 0;
}

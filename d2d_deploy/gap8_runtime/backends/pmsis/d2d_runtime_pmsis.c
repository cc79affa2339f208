/* d2d_runtime_pmsis.c -- the GAP8 backend of d2d_runtime.h on the GAP SDK's PMSIS API.
 *
 * Compiled in this repository's CI against the GAP SDK's own headers (gap_sdk a23026507efe,
 * PulpOS v1 for GAP8: gap8/rtos/pulp/pulp-os + rtos/pmsis/api, tests/test_gap_sdk.py), not
 * linked or run: there is no GAP toolchain here. Calls used: pi_cl_dma_cmd(ext, loc, size,
 * dir, cmd), pi_cl_dma_cmd_2d(ext, loc, size, stride, length, dir, cmd) with size = total
 * bytes, stride = L2 bytes between row starts, length = bytes per row; pi_cl_dma_cmd_wait,
 * pi_cl_team_fork(nb_cores, entry, arg), pi_cl_team_nb_cores, pi_cl_team_barrier,
 * pi_core_id, pi_cl_l1_malloc / pi_cl_l1_free on the cluster device, pi_perf_conf / reset /
 * start / read. Build with -DD2D_BACKEND_PMSIS (d2d_runtime.h then embeds pi_cl_dma_cmd_t in
 * the job). The L3 part (HyperRAM + the image in flash) is at the end.
 *
 * d2d_l1_init runs at start-up on the fabric controller (the L1 block is reserved before the
 * cluster task starts, so a shortage is reported with its numbers, not mid-network); every
 * other call except d2d_core_id / d2d_n_cores / d2d_barrier is made from the cluster master
 * (core 0), outside a fork: the tile loop issues DMA and forks the compute (d2d_runtime.h).
 */
#include <stdarg.h>
#include <stdio.h>

#include "pmsis.h"
#include "rt/rt_api.h" /* PulpOS v1 rt_fs: the L3 image in flash */
#include "d2d_runtime.h"

static struct pi_device *cluster_dev;
static uint8_t *l1_base;
static uint32_t l1_size, l1_used;

void d2d_runtime_init(void)
{
    pi_perf_conf(1 << PI_PERF_CYCLES);
    pi_perf_reset();
    pi_perf_start();
}

void d2d_pmsis_set_cluster(struct pi_device *cluster)
{
    cluster_dev = cluster;
}

uint32_t d2d_pmsis_l1_largest_free(void)
{
    /* The allocator has no query in the PMSIS API: bisect with allocate-and-free. */
    uint32_t lo = 0, hi = 1u << 17; /* a block of lo bytes can be had, one of hi cannot */
    while (cluster_dev != NULL && hi - lo > 4u) {
        uint32_t mid = D2D_ALIGN4(lo + (hi - lo) / 2u);
        void *p = pi_cl_l1_malloc(cluster_dev, mid);
        if (p != NULL) {
            pi_cl_l1_free(cluster_dev, p, (int)mid);
            lo = mid;
        } else {
            hi = mid;
        }
    }
    return lo;
}

int d2d_l1_init(uint32_t bytes)
{
    if (cluster_dev == NULL) {
        printf("d2d_l1_init(%lu): no cluster device (call d2d_pmsis_set_cluster after pi_cluster_open)\n",
               (unsigned long)bytes);
        return -1;
    }
    l1_base = (uint8_t *)pi_cl_l1_malloc(cluster_dev, bytes);
    if (l1_base == NULL) {
        printf("d2d_l1_init: L1 block of %lu B not available, the largest free block is %lu B\n",
               (unsigned long)bytes, (unsigned long)d2d_pmsis_l1_largest_free());
        return -1;
    }
    l1_size = bytes;
    l1_used = 0;
    return 0;
}

void *d2d_l1_alloc(uint32_t bytes)
{
    uint32_t take = D2D_ALIGN4(bytes);
    uint8_t *p;
    if (l1_base == NULL || take > l1_size - l1_used) {
        printf("d2d_l1_alloc(%lu): L1 exhausted (%lu of %lu bytes used)\n", (unsigned long)bytes,
               (unsigned long)l1_used, (unsigned long)l1_size);
        return NULL;
    }
    p = l1_base + l1_used;
    l1_used += take;
    return p;
}

void d2d_l1_free(void *p, uint32_t bytes)
{
    (void)p;
    l1_used -= D2D_ALIGN4(bytes);
}

void d2d_l1_deinit(void)
{
    if (l1_base != NULL)
        pi_cl_l1_free(cluster_dev, l1_base, (int)l1_size);
    l1_base = NULL;
    l1_size = l1_used = 0;
}

void d2d_dma_l2_to_l1_async(d2d_dma_job_t *job, void *l1, const void *l2, uint32_t bytes)
{
    pi_cl_dma_cmd((uint32_t)l2, (uint32_t)l1, bytes, PI_CL_DMA_DIR_EXT2LOC, &job->cmd);
}

void d2d_dma_l1_to_l2_async(d2d_dma_job_t *job, void *l2, const void *l1, uint32_t bytes)
{
    pi_cl_dma_cmd((uint32_t)l2, (uint32_t)l1, bytes, PI_CL_DMA_DIR_LOC2EXT, &job->cmd);
}

void d2d_dma_l2_to_l1_2d_async(d2d_dma_job_t *job, void *l1, const void *l2, uint32_t count,
                               uint32_t chunk, uint32_t l2_stride)
{
    pi_cl_dma_cmd_2d((uint32_t)l2, (uint32_t)l1, count * chunk, l2_stride, chunk,
                     PI_CL_DMA_DIR_EXT2LOC, &job->cmd);
}

void d2d_dma_l1_to_l2_2d_async(d2d_dma_job_t *job, void *l2, const void *l1, uint32_t count,
                               uint32_t chunk, uint32_t l2_stride)
{
    pi_cl_dma_cmd_2d((uint32_t)l2, (uint32_t)l1, count * chunk, l2_stride, chunk,
                     PI_CL_DMA_DIR_LOC2EXT, &job->cmd);
}

void d2d_dma_kick(void)
{
    /* pi_cl_dma_cmd starts each transfer at once */
}

void d2d_dma_kick_when(int now)
{
    (void)now; /* likewise */
}

void d2d_dma_wait(d2d_dma_job_t *job)
{
    pi_cl_dma_cmd_wait(&job->cmd);
}

void d2d_team_fork(int n_cores, void (*fn)(void *arg), void *arg)
{
    pi_cl_team_fork(n_cores, fn, arg);
}

int d2d_core_id(void)
{
    return (int)pi_core_id();
}

int d2d_n_cores(void)
{
    return pi_cl_team_nb_cores();
}

void d2d_barrier(void)
{
    pi_cl_team_barrier();
}

uint32_t d2d_perf_read(void)
{
    return (uint32_t)pi_perf_read(PI_PERF_CYCLES);
}

uint32_t d2d_perf_dma(void)
{
    return 0; /* the cluster DMA runs beside the cores; its time is not in the cycle count */
}

void d2d_print(const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vprintf(fmt, ap);
    va_end(ap);
}

/* ---- L3: the AI-deck's HyperRAM through the
 * PMSIS HyperBus driver of the GAP SDK (rtos/pmsis/api/include/pmsis/drivers/hyperbus.h), the
 * L3 image read from the flash's read-only file system with PulpOS v1's rt_fs (rt/rt_fs.h;
 * the PMSIS bsp/ readfs layer is not part of the SDK snapshot this is compiled against).
 *
 * d2d_l3_init (fabric controller, at start-up): opens the HyperRAM (pi_hyper_conf_init,
 * type PI_HYPER_TYPE_RAM, pi_open_from_conf + pi_hyper_open), allocates the plan's L3 bytes
 * (pi_hyperram_alloc: L3 address 0 is that block's start), mounts the file system on the
 * "hyperflash" device (rt_fs_mount), opens l3_image.bin, checks its size against the one
 * the project was generated with, and copies it into HyperRAM through the scratch L2 given
 * to d2d_l3_configure (the network's arena; rt_fs_read, pi_hyper_write; both blocking). The generated Makefile puts l3_image.bin into
 * the flash image (READFS_FILES, README.md). The transfers of the network loop are cluster
 * requests (pi_cl_hyper_read / pi_cl_hyper_write, waited with pi_cl_hyper_read_wait /
 * pi_cl_hyper_write_wait) made by the cluster master. Compiled, not run, in this repository
 * (tests/test_gap_sdk.py).
 */
#define D2D_L3_IMAGE_FILE "l3_image.bin"
#define D2D_L3_BOUNCE_MAX 32768u /* bytes of one flash -> HyperRAM step (at most the scratch) */

static struct pi_device l3_ram;
static uint32_t l3_base, l3_size, l3_image_bytes, l3_bounce_bytes;
static uint8_t *l3_bounce;

void d2d_l3_configure(const uint8_t *image, uint32_t image_bytes, uint32_t l3_bytes, uint8_t *scratch,
                      uint32_t scratch_bytes)
{
    (void)image; /* pmsis: the image is the flash file, not an array in the program */
    l3_image_bytes = image_bytes;
    l3_size = l3_bytes;
    l3_bounce = scratch;
    l3_bounce_bytes = scratch_bytes < D2D_L3_BOUNCE_MAX ? scratch_bytes : D2D_L3_BOUNCE_MAX;
}

static int l3_load_image(void)
{
    rt_fs_conf_t fs_conf;
    rt_fs_t *fs;
    rt_file_t *file;
    uint32_t done = 0;
    if (l3_bounce == NULL || l3_bounce_bytes == 0) {
        printf("d2d_l3_init: no scratch L2 for the flash -> HyperRAM copy (d2d_l3_configure)\n");
        return -1;
    }
    rt_fs_conf_init(&fs_conf);
    fs = rt_fs_mount("hyperflash", &fs_conf, NULL);
    if (fs == NULL) {
        printf("d2d_l3_init: cannot mount the flash file system (was the image flashed? README.md)\n");
        return -1;
    }
    file = rt_fs_open(fs, D2D_L3_IMAGE_FILE, 0, NULL);
    if (file == NULL || file->size != l3_image_bytes) {
        printf("d2d_l3_init: flash file %s missing or not %lu B (flash this project's l3_image.bin)\n",
               D2D_L3_IMAGE_FILE, (unsigned long)l3_image_bytes);
        rt_fs_unmount(fs, NULL);
        return -1;
    }
    while (done < l3_image_bytes) {
        uint32_t n = l3_image_bytes - done < l3_bounce_bytes ? l3_image_bytes - done : l3_bounce_bytes;
        if (rt_fs_read(file, l3_bounce, n, NULL) != (int)n) {
            printf("d2d_l3_init: short read of %s at byte %lu\n", D2D_L3_IMAGE_FILE, (unsigned long)done);
            break;
        }
        pi_hyper_write(&l3_ram, l3_base + done, l3_bounce, n);
        done += n;
    }
    rt_fs_close(file, NULL);
    rt_fs_unmount(fs, NULL);
    return done == l3_image_bytes ? 0 : -1;
}

int d2d_l3_init(void)
{
    struct pi_hyper_conf conf;
    pi_hyper_conf_init(&conf);
    conf.type = PI_HYPER_TYPE_RAM;
    pi_open_from_conf(&l3_ram, &conf);
    if (pi_hyper_open(&l3_ram) != 0) {
        printf("d2d_l3_init: cannot open the HyperRAM\n");
        return -1;
    }
    l3_base = pi_hyperram_alloc(&l3_ram, l3_size);
    if (l3_base == 0) {
        /* 0 is the allocator's failure value; it hands out the END of its free block, so a
         * success at address 0 would need all of the HyperRAM (the plan never asks that) */
        printf("d2d_l3_init: cannot allocate %lu B of HyperRAM\n", (unsigned long)l3_size);
        pi_hyper_close(&l3_ram);
        return -1;
    }
    return l3_load_image();
}

void d2d_l3_to_l2_async(d2d_l3_job_t *job, void *l2, uint32_t l3_addr, uint32_t bytes)
{
    pi_cl_hyper_read(&l3_ram, l3_base + l3_addr, l2, bytes, &job->req);
    job->state = 0;
}

void d2d_l2_to_l3_async(d2d_l3_job_t *job, uint32_t l3_addr, const void *l2, uint32_t bytes)
{
    pi_cl_hyper_write(&l3_ram, l3_base + l3_addr, (void *)(uintptr_t)l2, bytes, &job->req);
    job->state = 1;
}

void d2d_l3_wait(d2d_l3_job_t *job)
{
    if (job->state == 1)
        pi_cl_hyper_write_wait(&job->req);
    else
        pi_cl_hyper_read_wait(&job->req);
}

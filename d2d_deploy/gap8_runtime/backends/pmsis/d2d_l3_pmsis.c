/* d2d_l3_pmsis.c -- the L3 part of d2d_runtime.h on GAP8: the AI-deck's HyperRAM through the
 * PMSIS HyperBus driver of the GAP SDK (rtos/pmsis/api/include/pmsis/drivers/hyperbus.h), the
 * L3 image read from the flash's read-only file system with PulpOS v1's rt_fs (rt/rt_fs.h;
 * the PMSIS bsp/ readfs layer is not part of the SDK snapshot this is compiled against).
 *
 * d2d_l3_init (fabric controller, at start-up): opens the HyperRAM (pi_hyper_conf_init,
 * type PI_HYPER_TYPE_RAM, pi_open_from_conf + pi_hyper_open), allocates the plan's L3 bytes
 * (pi_hyperram_alloc: L3 address 0 is that block's start), mounts the file system on the
 * "hyperflash" device (rt_fs_mount), opens l3_image.bin, checks its size against the one
 * the project was generated with, and copies it into HyperRAM through one L2 bounce buffer
 * (rt_fs_read, pi_hyper_write; both blocking). The generated Makefile puts l3_image.bin into
 * the flash image (READFS_FILES, README.md). The transfers of the network loop are cluster
 * requests (pi_cl_hyper_read / pi_cl_hyper_write, waited with pi_cl_hyper_read_wait /
 * pi_cl_hyper_write_wait) made by the cluster master. Compiled, not run, in this repository
 * (tests/test_gap_sdk.py).
 */
#include <stdio.h>

#include "pmsis.h"
#include "rt/rt_api.h"
#include "d2d_runtime.h"

#define D2D_L3_IMAGE_FILE "l3_image.bin"
#define D2D_L3_BOUNCE_BYTES 4096u /* L2 bytes of the flash -> HyperRAM copy buffer */

static struct pi_device l3_ram;
static uint32_t l3_base, l3_size, l3_image_bytes;

void d2d_l3_configure(const uint8_t *image, uint32_t image_bytes, uint32_t l3_bytes)
{
    (void)image; /* pmsis: the image is the flash file, not an array in the program */
    l3_image_bytes = image_bytes;
    l3_size = l3_bytes;
}

static int l3_load_image(void)
{
    rt_fs_conf_t fs_conf;
    rt_fs_t *fs;
    rt_file_t *file;
    uint8_t *bounce;
    uint32_t done = 0;
    int ok = 0;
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
    bounce = (uint8_t *)pi_l2_malloc(D2D_L3_BOUNCE_BYTES);
    if (bounce == NULL) {
        printf("d2d_l3_init: no %u B of L2 for the flash -> HyperRAM copy\n", D2D_L3_BOUNCE_BYTES);
    } else {
        while (done < l3_image_bytes) {
            uint32_t n = l3_image_bytes - done < D2D_L3_BOUNCE_BYTES ? l3_image_bytes - done : D2D_L3_BOUNCE_BYTES;
            if (rt_fs_read(file, bounce, n, NULL) != (int)n) {
                printf("d2d_l3_init: short read of %s at byte %lu\n", D2D_L3_IMAGE_FILE, (unsigned long)done);
                break;
            }
            pi_hyper_write(&l3_ram, l3_base + done, bounce, n);
            done += n;
        }
        ok = done == l3_image_bytes;
        pi_l2_free(bounce, D2D_L3_BOUNCE_BYTES);
    }
    rt_fs_close(file, NULL);
    rt_fs_unmount(fs, NULL);
    return ok ? 0 : -1;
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

/* pmsis_checked.h -- force-included by tests/test_gap_sdk.py after the SDK's chip config:
 * redeclares the PMSIS calls whose failure the generated code must handle with
 * warn_unused_result (GCC merges the attribute into the SDK's own declarations, which carry
 * none), so ignoring one of their results is a compile error under -Werror. Prototypes as in
 * rtos/pmsis/api/include/pmsis (cluster_sync/fc_to_cl_delegate.h, rtos/malloc/l2_malloc.h, cl_l1_malloc.h). */
#ifndef PMSIS_CHECKED_H
#define PMSIS_CHECKED_H
#include <stdint.h>
struct pi_device;
struct pi_cluster_task;
int pi_cluster_open(struct pi_device *device) __attribute__((warn_unused_result));
int pi_cluster_send_task_to_cl(struct pi_device *device, struct pi_cluster_task *task)
    __attribute__((warn_unused_result));
void *pi_l2_malloc(int size) __attribute__((warn_unused_result));
void *pi_cl_l1_malloc(struct pi_device *device, uint32_t size) __attribute__((warn_unused_result));
#endif

/* d2d_perf_host.c -- the host backend's counter: process CPU time in microseconds (only
 * informational; instruction counts come from the rv32 backend). The rest of the host runtime
 * is backends/common/d2d_runtime_seq.c. */
#include <time.h>

#include "d2d_runtime.h"

uint32_t d2d_perf_read(void)
{
    return (uint32_t)((double)clock() * (1e6 / (double)CLOCKS_PER_SEC));
}

/* The core's running clock in GHz (the boost clock the kernel sees; the VM hides the cycle
 * counters from perf): 2e9 dependent 64-bit integer adds, one cycle each on x86-64.
 *   gcc -O1 -o target/clock_ghz tools/bench/clock_ghz.c && target/clock_ghz      (tools/bench/targets_ab.sh) */
#include <stdio.h>
#include <time.h>

int main(void) {
    struct timespec a, b;
    const long n = 2000000000L;
    long x = 0;
    clock_gettime(CLOCK_MONOTONIC, &a);
    __asm__ volatile("mov %1, %%rcx\n1:\n add $1, %0\n add $1, %0\n add $1, %0\n add $1, %0\n"
                     " dec %%rcx\n jnz 1b\n"
                     : "+r"(x)
                     : "r"(n / 4)
                     : "rcx");
    clock_gettime(CLOCK_MONOTONIC, &b);
    double s = (double)(b.tv_sec - a.tv_sec) + (double)(b.tv_nsec - a.tv_nsec) * 1e-9;
    printf("%.3f\n", (double)x / s / 1e9);
    return 0;
}

/* Benchmark firmware: the MPC kernel on the thesis' Section 9.3.1 closed loop.
 *
 * Built by cubex_pin.embedded.bench (via `cubex bench-target`) with a generated header
 * "bench_data.h" that defines
 *   BENCH_STEPS, BENCH_NX, BENCH_NU           sequence length, state and input sizes
 *   bench_x0[BENCH_STEPS][BENCH_NX]           the states of the closed loop (float32)
 *   BENCH_SOLVE(ws, x0, u0, iters)            the kernel's PREFIX_solve
 *   BENCH_WORKSPACE()                         pointer to the kernel's workspace (static)
 *   BENCH_INIT(ws)                            the kernel's PREFIX_init
 * It first validates the instruction counter on a loop of known length, then solves the
 * states in order (the kernel's warm start carries over, as in the controller) and
 * prints one line per solve.  Output protocol (one record per line, parsed by
 * cubex_pin/embedded/qemu.py):
 *   CUBEX-BENCH 1
 *   UNIT <counter unit>
 *   CAL EMPTY <count>                  two back-to-back counter reads
 *   CAL LOOP <n> <count>               n iterations of "subs; bne" (2n instructions)
 *   STEP <k> <status> <iters> <count> <u0 bits as 0x%08x>...
 *   END <steps>
 * The u0 values are printed as their IEEE-754 bit patterns, so host and target
 * values compare exactly.
 */
#include <stdint.h>
#include <string.h>

#include "bench_data.h"
#include "hal.h"
#include "semihost.h"

/* Loop lengths of the counter check: the differences must be exactly 2 per iteration. */
static const uint32_t cal_loops[] = {1000u, 2000u, 4000u, 100000u};

static void put(const char *text)
{
    hal_debug_print(text);
}

static void put_u32(uint32_t v)
{
    char buf[12];
    put(" ");
    put(semihost_fmt_u32(buf, v));
}

static void put_hex(uint32_t v)
{
    char buf[12];
    put(" ");
    put(semihost_fmt_hex32(buf, v));
}

/* n iterations of a 2-instruction loop (subs + bne); n >= 1.  Written in assembly so
 * the compiler cannot change its length. */
__attribute__((noinline)) static void known_loop(uint32_t n)
{
    __asm__ volatile("1:\n\tsubs %0, %0, #1\n\tbne 1b" : "+r"(n) : : "cc");
}

__attribute__((noinline)) static uint32_t count_loop(uint32_t n)
{
    uint32_t t0 = hal_counter();
    known_loop(n);
    return hal_counter() - t0;
}

__attribute__((noinline)) static uint32_t count_empty(void)
{
    uint32_t t0 = hal_counter();
    return hal_counter() - t0;
}

static void calibrate(void)
{
    put("CAL EMPTY");
    put_u32(count_empty());
    put("\n");
    for (size_t i = 0; i < sizeof cal_loops / sizeof cal_loops[0]; ++i) {
        put("CAL LOOP");
        put_u32(cal_loops[i]);
        put_u32(count_loop(cal_loops[i]));
        put("\n");
    }
}

static uint32_t float_bits(float f)
{
    uint32_t bits;
    memcpy(&bits, &f, sizeof bits); /* the defined way to read a float's representation */
    return bits;
}

int main(void)
{
    hal_init();
    put("CUBEX-BENCH 1\nUNIT ");
    put(hal_counter_unit());
    put("\n");
    calibrate();
    void *ws = BENCH_WORKSPACE();
    BENCH_INIT(ws);
    for (uint32_t k = 0; k < BENCH_STEPS; ++k) {
        float u0[BENCH_NU];
        int iters = 0;
        uint32_t t0 = hal_counter();
        int status = BENCH_SOLVE(ws, bench_x0[k], u0, &iters);
        uint32_t count = hal_counter() - t0;
        put("STEP");
        put_u32(k);
        put_u32((uint32_t)status);
        put_u32((uint32_t)iters);
        put_u32(count);
        for (int j = 0; j < BENCH_NU; ++j) {
            put_hex(float_bits(u0[j]));
        }
        put("\n");
    }
    put("END");
    put_u32(BENCH_STEPS);
    put("\n");
    return 0;
}

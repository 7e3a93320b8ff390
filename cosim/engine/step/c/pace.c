/* Real-time pacing of the step loop: step n starts no earlier than its absolute deadline.
 *
 * cosim/engine/step/pacing.py builds this file and owns the pace_t below; the Pace instruction of the
 * step plan (cosim/engine/step/instructions.py) calls cosim_pace(P, n) at the top of every step, from
 * the C loop (loop.c, through this function's address) and from the Python loop (ctypes) alike.
 *
 * The deadline of step n is base + (n - n_base) * period (CLOCK_MONOTONIC, ns), period = h / factor;
 * the first paced step sets base to its start.  A step is waited for with clock_nanosleep(TIMER_ABSTIME)
 * (an absolute deadline: no drift from the time the wait itself took).  A step whose caller arrives
 * after its deadline is an overrun: it is counted and runs at once (never skipped).  Policy
 * CATCH_UP keeps the schedule (the steps after it run back to back until the loop is on time
 * again); SLIP moves the schedule: base becomes that step's start, so every later deadline is late
 * by the overrun (the total in slipped_ns).
 *
 * Per step: lateness (start minus deadline, >= 0) and the loop's own compute time (from the start of
 * the previous step to the arrival at this one, the wait excluded) go into log-linear histograms
 * (64 bins per octave: <= 1.6 % relative resolution; bins 0..63 are exact ns).
 *
 * The first paced step sets the calling thread's timer slack to 1 ns (Linux, PR_SET_TIMERSLACK):
 * the default 50 us slack of a normal thread let every wake-up come up to 50 us after its deadline,
 * half of a 10 kHz step (SCHED_FIFO threads have none, so rt_priority hid it).  It stays so for
 * the rest of the thread: the run's own process, the isolated child, in the default case.
 */
#define _POSIX_C_SOURCE 200809L   /* clock_nanosleep, CLOCK_MONOTONIC under -std=c99 */
#include <errno.h>
#include <stddef.h>
#include <stdint.h>
#include <time.h>
#ifdef __linux__
#include <sys/prctl.h>
#endif

#define EXPORT __attribute__((visibility("default")))
#define SUB 64
#define NBINS (SUB + 58 * SUB)   /* up to 2^64 ns */

enum { CATCH_UP = 0, SLIP = 1 };

typedef struct {
    double period;          /* wall ns per step: h / factor * 1e9 */
    int32_t policy, started;
    int64_t n_base, base;   /* the schedule: step n_base is due at base (ns) */
    int64_t first, n_first; /* the first paced step's start and index (achieved factor) */
    int64_t last, n_last;   /* the latest step's start and index */
    int64_t steps, overruns, slipped_ns;
    int64_t late_max, comp_max;
    int64_t late_max_n, comp_max_n; /* the steps of the maxima */
    double late_sum, comp_sum;
    int64_t late_hist[NBINS], comp_hist[NBINS];
} pace_t;

static inline int64_t now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000 + ts.tv_nsec;
}

static inline int bin(int64_t v)
{
    if (v < SUB) return v < 0 ? 0 : (int)v;
    const int e = 63 - __builtin_clzll((unsigned long long)v);   /* >= 6 */
    return SUB + (e - 6) * SUB + (int)((v >> (e - 6)) & (SUB - 1));
}

EXPORT int cosim_pace_bins(void) { return NBINS; }

/* The histogram bin of v ns (the reader's tests check it against the edges). */
EXPORT int cosim_pace_bin(int64_t v) { return bin(v); }

/* Lower edge (ns) of histogram bin b, for the reader's percentiles. */
EXPORT int64_t cosim_pace_bin_lo(int b)
{
    if (b < SUB) return b;
    const int e = (b - SUB) / SUB + 6, sub = (b - SUB) % SUB;
    return ((int64_t)SUB + sub) << (e - 6);
}

EXPORT void cosim_pace(pace_t *P, int64_t n)
{
    const int64_t arrive = now_ns();
    int64_t start = arrive, deadline = arrive;
    if (!P->started) {
#ifdef __linux__
        prctl(PR_SET_TIMERSLACK, 1UL, 0UL, 0UL, 0UL);   /* see the top of this file */
#endif
        P->started = 1;
        P->base = P->first = arrive;
        P->n_base = P->n_first = n;
    } else {
        const int64_t comp = arrive - P->last;
        P->comp_sum += (double)comp;
        if (comp > P->comp_max) {
            P->comp_max = comp;
            P->comp_max_n = n - 1;
        }
        P->comp_hist[bin(comp)]++;
        deadline = P->base + (int64_t)((double)(n - P->n_base) * P->period);
        if (arrive > deadline) {
            P->overruns++;
            if (P->policy == SLIP) {
                P->slipped_ns += arrive - deadline;
                P->base = arrive;
                P->n_base = n;
            }
        } else {
            struct timespec ts = {deadline / 1000000000, deadline % 1000000000};
            while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL) == EINTR) {
            }
            start = now_ns();
        }
    }
    const int64_t late = start - deadline;
    P->late_sum += (double)late;
    if (late > P->late_max) {
        P->late_max = late;
        P->late_max_n = n;
    }
    P->late_hist[bin(late)]++;
    P->steps++;
    P->last = start;
    P->n_last = n;
}

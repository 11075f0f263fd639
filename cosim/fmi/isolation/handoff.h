/* A round trip's hand-off between the proxy and its worker: a sequence number posted in a word of
 * the shared block and waited for on the other side. The waiter spins first (a step of a small
 * FMU takes microseconds, less than a sleep and a wake-up), then sleeps on a futex in slices,
 * asking after each whether the other process is still there. A word holds the number << 1 and
 * bit 0 says a waiter sleeps on it, so that a post makes the futex system call only then. */
#ifndef FMI2_PROXY_HANDOFF_H
#define FMI2_PROXY_HANDOFF_H

#ifndef _GNU_SOURCE
#error "define _GNU_SOURCE before the first include (sched_getaffinity, CPU_COUNT)"
#endif
#include <errno.h>
#include <linux/futex.h>
#include <sched.h>
#include <stdint.h>
#include <sys/syscall.h>
#include <time.h>
#include <unistd.h>

#define HANDOFF_SEQ_MASK 0x7fffffffu

static inline void handoff_pause(void) {
#if defined(__x86_64__) || defined(__i386__)
    __builtin_ia32_pause();
#elif defined(__aarch64__)
    __asm__ __volatile__("yield");
#endif
}

static inline int64_t handoff_now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000 + ts.tv_nsec;
}

/* How long a waiter spins, learnt from how long it waited: spinning pays when the other side
 * answers within the spin, and only when it runs at the same time on another CPU. On a loaded
 * machine the answers come late (the other side waits for a CPU), the spin would take a CPU from
 * it, and the waiter sleeps at once; when the answers come quickly again it spins again. */
typedef struct {
    int64_t cap_ns;     /* the longest spin; 0 on a single CPU */
    int64_t typical_ns; /* a running mean of the waits */
} HandoffSpin;

static inline HandoffSpin handoff_spin(int64_t cap_ns) {
    cpu_set_t set;
    const int cpus = sched_getaffinity(0, sizeof set, &set) == 0 ? CPU_COUNT(&set) : 1;
    const HandoffSpin s = {cpus > 1 ? cap_ns : 0, cap_ns / 4};
    return s;
}

static inline int64_t handoff_budget(const HandoffSpin *s) {
    if (s->typical_ns >= s->cap_ns) return 0;
    return 2 * s->typical_ns < s->cap_ns ? 2 * s->typical_ns : s->cap_ns;
}

static inline void handoff_post(uint32_t *word, uint32_t seq) {
    const uint32_t old = __atomic_exchange_n(word, (seq & HANDOFF_SEQ_MASK) << 1, __ATOMIC_SEQ_CST);
    if (old & 1u) syscall(SYS_futex, word, FUTEX_WAKE, 1, NULL, NULL, 0);
}

static inline int handoff_posted(uint32_t *word, uint32_t seq) {
    return (__atomic_load_n(word, __ATOMIC_ACQUIRE) >> 1) == (seq & HANDOFF_SEQ_MASK);
}

static inline int handoff_sleep(uint32_t *word, uint32_t seq, int64_t slice_ns, int (*alive)(void *), void *arg) {
    const struct timespec slice = {(time_t)(slice_ns / 1000000000), (long)(slice_ns % 1000000000)};
    for (;;) {
        uint32_t v = __atomic_load_n(word, __ATOMIC_ACQUIRE);
        if ((v >> 1) == (seq & HANDOFF_SEQ_MASK)) return 1;
        if (!(v & 1u) && !__atomic_compare_exchange_n(word, &v, v | 1u, 0, __ATOMIC_SEQ_CST, __ATOMIC_ACQUIRE))
            continue; /* posted meanwhile: look again */
        if (syscall(SYS_futex, word, FUTEX_WAIT, v | 1u, &slice, NULL, 0) != 0 && errno == ETIMEDOUT &&
            !handoff_posted(word, seq) && !alive(arg))
            return 0;
    }
}

/* Wait until `seq` is posted in *word: 1, or 0 as soon as alive(arg) says the other side is gone. */
static inline int handoff_wait(uint32_t *word, uint32_t seq, HandoffSpin *spin, int64_t slice_ns, int (*alive)(void *),
                               void *arg) {
    if (handoff_posted(word, seq)) return 1;
    if (!spin->cap_ns) return handoff_sleep(word, seq, slice_ns, alive, arg);
    const int64_t start = handoff_now_ns(), until = start + handoff_budget(spin);
    int ok = 0;
    for (unsigned k = 1;; k++) {
        if (handoff_posted(word, seq)) {
            ok = 1;
            break;
        }
        if (k % 16u == 0 && handoff_now_ns() >= until) break;
        handoff_pause();
    }
    if (!ok) ok = handoff_sleep(word, seq, slice_ns, alive, arg);
    spin->typical_ns += (handoff_now_ns() - start - spin->typical_ns) / 8;
    return ok;
}

#endif

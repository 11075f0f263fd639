/* The compiled loop's thread pool (cosim_loop.h): a few threads started once per run and woken for
 * every job, a job being one tick's independent tasks. A job of a large system takes tens of
 * microseconds, so the pool must not cost more than a few: a worker done with its share spins on
 * the job counter for a while (the next tick comes within microseconds), and only then sleeps on a
 * condition variable; the caller, its own share done, waits for the others alike. The spin ends
 * on its own, so a pool between chunks of the run (the master's Python side working) or a
 * machine with fewer free cores than workers costs no more than one spin per job. */
#define _POSIX_C_SOURCE 200809L
#include "cosim_loop.h"

#include <pthread.h>
#include <stdatomic.h>
#include <stdlib.h>

/* rounds of the spin before sleeping: about 20-100 us, longer than the gap between two ticks */
enum { SPIN_ROUNDS = 20000 };

static void cpu_relax(void) {
#if defined(__x86_64__) || defined(__i386__)
    __builtin_ia32_pause();
#elif defined(__aarch64__)
    __asm__ __volatile__("yield");
#endif
}

typedef struct {
    CosimPool *pool;
    int32_t index;
} Worker;

struct CosimPool {
    int32_t workers, started;
    pthread_t threads[COSIM_MAX_WORKERS];
    Worker worker[COSIM_MAX_WORKERS];
    pthread_mutex_t lock;
    pthread_cond_t wake, done;
    cosim_pool_job_fn fn;
    void *job;
    atomic_uint_fast64_t epoch; /* jobs handed out; a worker runs each new one */
    atomic_int pending;         /* workers (not the caller) still running the current job */
    atomic_int sleeping;        /* workers asleep on `wake` */
    atomic_int caller_asleep;   /* the caller asleep on `done` */
    atomic_bool quit;
};

/* The next epoch after `seen`: spinning first, then asleep. The sleeper count is raised before the
 * epoch is read again, and the caller raises the epoch before reading the count (both sequentially
 * consistent), so a wake-up is never missed. */
static uint_fast64_t next_epoch(CosimPool *p, uint_fast64_t seen) {
    uint_fast64_t e;
    for (int k = 0; k < SPIN_ROUNDS; k++) {
        if ((e = atomic_load_explicit(&p->epoch, memory_order_acquire)) != seen) return e;
        cpu_relax();
    }
    pthread_mutex_lock(&p->lock);
    atomic_fetch_add(&p->sleeping, 1);
    while ((e = atomic_load(&p->epoch)) == seen) pthread_cond_wait(&p->wake, &p->lock);
    atomic_fetch_sub(&p->sleeping, 1);
    pthread_mutex_unlock(&p->lock);
    return e;
}

static void *worker_main(void *arg) {
    const Worker *w = arg;
    CosimPool *p = w->pool;
    uint_fast64_t seen = 0;
    for (;;) {
        seen = next_epoch(p, seen);
        if (atomic_load(&p->quit)) return NULL;
        p->fn(p->job, w->index);
        if (atomic_fetch_sub(&p->pending, 1) == 1 && atomic_load(&p->caller_asleep)) {
            pthread_mutex_lock(&p->lock);
            pthread_cond_signal(&p->done);
            pthread_mutex_unlock(&p->lock);
        }
    }
}

static void wake_workers(CosimPool *p) {
    atomic_fetch_add(&p->epoch, 1);
    if (atomic_load(&p->sleeping)) {
        pthread_mutex_lock(&p->lock);
        pthread_cond_broadcast(&p->wake);
        pthread_mutex_unlock(&p->lock);
    }
}

void cosim_pool_run(CosimPool *p, cosim_pool_job_fn fn, void *job) {
    p->fn = fn;
    p->job = job;
    atomic_store(&p->pending, p->workers - 1);
    wake_workers(p); /* publishes fn and job with the epoch */
    fn(job, 0);
    for (int k = 0; k < SPIN_ROUNDS; k++) {
        if (atomic_load_explicit(&p->pending, memory_order_acquire) == 0) return;
        cpu_relax();
    }
    pthread_mutex_lock(&p->lock);
    atomic_store(&p->caller_asleep, 1);
    while (atomic_load(&p->pending) != 0) pthread_cond_wait(&p->done, &p->lock);
    atomic_store(&p->caller_asleep, 0);
    pthread_mutex_unlock(&p->lock);
}

void cosim_pool_free(CosimPool *p) {
    if (!p) return;
    atomic_store(&p->quit, true);
    wake_workers(p);
    for (int32_t k = 0; k < p->started; k++) pthread_join(p->threads[k], NULL);
    pthread_cond_destroy(&p->done);
    pthread_cond_destroy(&p->wake);
    pthread_mutex_destroy(&p->lock);
    free(p);
}

CosimPool *cosim_pool_create(int32_t workers) {
    CosimPool *p;
    if (workers < 1 || workers > COSIM_MAX_WORKERS) return NULL;
    p = calloc(1, sizeof *p);
    if (!p) return NULL;
    p->workers = workers;
    pthread_mutex_init(&p->lock, NULL);
    pthread_cond_init(&p->wake, NULL);
    pthread_cond_init(&p->done, NULL);
    atomic_init(&p->epoch, 0);
    atomic_init(&p->pending, 0);
    atomic_init(&p->sleeping, 0);
    atomic_init(&p->caller_asleep, 0);
    atomic_init(&p->quit, false);
    for (int32_t k = 1; k < workers; k++) {
        p->worker[k] = (Worker){p, k};
        if (pthread_create(&p->threads[p->started], NULL, worker_main, &p->worker[k]) != 0) {
            cosim_pool_free(p);
            return NULL;
        }
        p->started++;
    }
    return p;
}

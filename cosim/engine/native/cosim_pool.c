/* The compiled loop's thread pool (cosim_loop.h): a few threads started once per run and woken for
 * every job: one tick's independent tasks, or the groups' many periods. The waits are the
 * isolation's hand-off (cosim/fmi/isolation/handoff.h): a word per worker that the caller posts a
 * job's number in, and one that the worker finishing last posts it back in; each side spins
 * first, as long as its recent waits say the other answers within the spin (a tick's job comes
 * within microseconds), and otherwise sleeps on the futex at once (the groups' jobs come a tenth
 * of a second apart; a machine with fewer free cores than workers). */
#define _GNU_SOURCE
#include "cosim_loop.h"
#include "handoff.h"

#include <pthread.h>
#include <stdatomic.h>
#include <stdlib.h>
#include <sys/syscall.h>
#include <unistd.h>

/* the longest spin of a wait, and a sleeper's slice (threads of one process: it never asks for
 * the other side, which cannot be gone) */
enum { SPIN_CAP_NS = 100000, SLEEP_SLICE_NS = 1000000000 };

typedef struct {
    uint32_t wake;    /* the job number posted to this worker */
    HandoffSpin spin; /* of this worker's waits for a job */
    char pad[64];     /* no cache line shared with the next worker's word */
} WorkerSlot;

typedef struct {
    CosimPool *pool;
    int32_t index;
} Worker;

struct CosimPool {
    int32_t workers, started;
    pthread_t threads[COSIM_MAX_WORKERS];
    Worker worker[COSIM_MAX_WORKERS];
    WorkerSlot slot[COSIM_MAX_WORKERS];
    uint32_t done;        /* the number of the last job every worker finished */
    HandoffSpin caller;   /* of the caller's waits for the workers */
    uint32_t job_number;  /* the caller's own count */
    cosim_pool_job_fn fn; /* the job, published by the post of its number */
    void *job;
    atomic_int pending; /* workers (not the caller) still running the current job */
    atomic_bool quit;
};

static int always_alive(void *unused) {
    (void)unused;
    return 1;
}

static void *worker_main(void *arg) {
    const Worker *w = arg;
    CosimPool *p = w->pool;
    for (uint32_t seq = 1;; seq++) {
        handoff_wait(&p->slot[w->index].wake, seq, &p->slot[w->index].spin, SLEEP_SLICE_NS, always_alive, NULL);
        if (atomic_load(&p->quit)) return NULL;
        p->fn(p->job, w->index);
        if (atomic_fetch_sub(&p->pending, 1) == 1) handoff_post(&p->done, seq);
    }
}

static void post_to_workers(CosimPool *p) {
    p->job_number++;
    for (int32_t k = 1; k < p->workers; k++) handoff_post(&p->slot[k].wake, p->job_number);
}

void cosim_pool_run(CosimPool *p, cosim_pool_job_fn fn, void *job) {
    p->fn = fn;
    p->job = job;
    atomic_store(&p->pending, p->workers - 1);
    post_to_workers(p); /* publishes fn and job with the number (sequentially consistent) */
    fn(job, 0);
    if (p->workers > 1) handoff_wait(&p->done, p->job_number, &p->caller, SLEEP_SLICE_NS, always_alive, NULL);
}

void cosim_pool_free(CosimPool *p) {
    if (!p) return;
    atomic_store(&p->quit, true);
    post_to_workers(p);
    for (int32_t k = 0; k < p->started; k++) pthread_join(p->threads[k], NULL);
    free(p);
}

CosimPool *cosim_pool_create(int32_t workers) {
    CosimPool *p;
    if (workers < 1 || workers > COSIM_MAX_WORKERS) return NULL;
    p = calloc(1, sizeof *p);
    if (!p) return NULL;
    p->workers = workers;
    p->caller = handoff_spin(SPIN_CAP_NS);
    atomic_init(&p->pending, 0);
    atomic_init(&p->quit, false);
    for (int32_t k = 1; k < workers; k++) {
        p->worker[k] = (Worker){p, k};
        p->slot[k].spin = handoff_spin(SPIN_CAP_NS);
        if (pthread_create(&p->threads[p->started], NULL, worker_main, &p->worker[k]) != 0) {
            p->workers = k; /* the threads started so far are told to quit */
            cosim_pool_free(p);
            return NULL;
        }
        p->started++;
    }
    return p;
}

int64_t cosim_thread_id(void) { return (int64_t)syscall(SYS_gettid); }

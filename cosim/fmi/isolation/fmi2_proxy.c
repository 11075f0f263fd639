/* The proxy of an isolated FMU: an FMI 2.0 binary that the importer loads in place of the FMU's own.
 * Each instance starts a worker process (fmi2_worker) that loads the real binary and forwards every
 * call to it over a shared block (protocol.h). A crash of the FMU ends the worker only: the call that
 * crashed returns fmi2Fatal with a log line naming the call, the time and the signal, and every
 * later call returns fmi2Fatal, so the importer stops cleanly and keeps what it recorded.
 *
 * A communication step is one round trip: once the instance steps, its Sets of Reals, Integers and
 * Booleans wait in the block and travel with the next call (the worker makes them first, in order;
 * one that fails stops that call, and a log line names it); after a successful fmi2DoStep the
 * worker also makes the Gets the importer made after the previous steps, and the proxy answers the
 * same Gets from the block until the next call that can change the FMU. So the importer's calls
 * reach the FMU as they would in process, in the same order, and give the same values.
 *
 * The proxy finds the real binary and the worker from a file beside itself, <this binary>.target:
 * the real binary's path on the first line, the worker's on the second (cosim/fmi/isolation.py
 * writes it). */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <fcntl.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/wait.h>
#include <unistd.h>

#include "fmi2Functions.h"
#include "handoff.h"
#include "payload.h"
#include "protocol.h"

/* The longest spin for the worker's reply before sleeping on it (a small FMU's step takes a few
 * microseconds), and how often a sleeping wait asks whether the worker still lives. */
#define PROXY_SPIN_NS  100000
#define PROXY_SLICE_NS 2000000
#define MAX_PREFETCH   64 /* Gets answered from the block */

typedef struct {
    pid_t pid;
    unsigned char *shm;
    ProxyHeader *hdr;
    fmi2CallbackFunctions cb;
    char name[256];
    double time; /* of the latest call that has one: what a crash report names */
    int dead;
    uint32_t seq;     /* of the latest round trip */
    HandoffSpin spin; /* waiting for the worker's replies, when it is not kept on the proxy's CPU */
    int worker_cpu;   /* the CPU the worker is kept on: the importer's at the latest round trip; -1: none */
    int stepping;     /* since the latest fmi2DoStep: Sets wait for the next call */
    int fresh;        /* nothing but reads since a successful fmi2DoStep: the prefetch area holds what
                         the FMU would answer now, and a Get not there is learnt */
    uint32_t n_sets;  /* deferred Sets in the sets area */
    size_t sets_used; /* bytes */
    uint32_t n_prefetch;
    size_t prefetch_used;
    char *strings; /* fmi2GetString's values, valid until the next call */
    size_t strings_size;
    const char **string_values;
    size_t string_values_size;
} Proxy;

/* ----------------------------------------------------------------------------------- logging */

static void log_line(const Proxy *p, fmi2Status status, const char *category, const char *message) {
    char text[4096];
    if (!p->cb.logger) return;
    snprintf(text, sizeof text, "%s", message);
    for (char *c = text; *c; c++) /* the importer's logger takes a format string */
        if (*c == '%') *c = '#';
    p->cb.logger(p->cb.componentEnvironment, p->name, status, category, text);
}

/* Hand the FMU's log lines of the last call to the importer's logger, in order. */
static void replay_log(Proxy *p) {
    size_t at = 0;
    while (at + sizeof(ProxyLogRecord) <= p->hdr->log_used) {
        ProxyLogRecord rec;
        memcpy(&rec, p->shm + PROXY_HEADER_SIZE + at, sizeof rec);
        const char *category = (const char *)p->shm + PROXY_HEADER_SIZE + at + sizeof rec;
        log_line(p, (fmi2Status)rec.status, category, category + rec.category_size);
        at += sizeof rec + rec.category_size + rec.message_size;
    }
    if (p->hdr->log_dropped) {
        char text[128];
        snprintf(text, sizeof text, "isolated FMU: %llu log lines dropped (log area full)",
                 (unsigned long long)p->hdr->log_dropped);
        log_line(p, fmi2Warning, "logStatusWarning", text);
    }
    p->hdr->log_used = 0;
    p->hdr->log_dropped = 0;
}

static const char *status_name(int status) {
    static const char *const names[] = {"fmi2OK",    "fmi2Warning", "fmi2Discard",
                                        "fmi2Error", "fmi2Fatal",   "fmi2Pending"};
    return status >= 0 && status <= 5 ? names[status] : "an unknown status";
}

static const char *record_function(const ProxyRecord *r) {
    switch (r->call) {
    case CALL_SET_REAL: return "fmi2SetReal";
    case CALL_SET_INTEGER: return "fmi2SetInteger";
    case CALL_SET_BOOLEAN: return "fmi2SetBoolean";
    default: return "fmi2Set";
    }
}

/* Deferred Set k, whose call came before `function` in the same round trip. */
static const ProxyRecord *deferred_set(const Proxy *p, int32_t k) {
    const ProxyRecord *r = (const ProxyRecord *)(p->shm + PROXY_SETS_OFFSET);
    for (int32_t j = 0; j < k; j++) r = (const ProxyRecord *)((const unsigned char *)r + r->size);
    return r;
}

static void report_death(Proxy *p, const char *function) {
    int status = 0;
    char text[768], call[256];
    pid_t r = waitpid(p->pid, &status, 0);
    replay_log(p);
    if (p->hdr->executing >= 0 && (uint32_t)p->hdr->executing < p->hdr->n_sets)
        snprintf(call, sizeof call, "%s (deferred until %s)", record_function(deferred_set(p, p->hdr->executing)),
                 function);
    else if (p->hdr->executing == PROXY_EXECUTING_PREFETCH)
        snprintf(call, sizeof call, "%s (in the Gets that follow it)", function);
    else snprintf(call, sizeof call, "%s", function);
    function = call;
    if (r == p->pid && WIFSIGNALED(status))
        snprintf(text, sizeof text, "%s at t = %.15g s: the isolated FMU process (pid %d) died of signal %d (%s)",
                 function, p->time, (int)p->pid, WTERMSIG(status), strsignal(WTERMSIG(status)));
    else if (r == p->pid && WIFEXITED(status))
        snprintf(text, sizeof text, "%s at t = %.15g s: the isolated FMU process (pid %d) exited with status %d",
                 function, p->time, (int)p->pid, WEXITSTATUS(status));
    else
        snprintf(text, sizeof text, "%s at t = %.15g s: the isolated FMU process (pid %d) is gone", function, p->time,
                 (int)p->pid);
    log_line(p, fmi2Fatal, "logStatusFatal", text);
    p->dead = 1;
    p->pid = 0;
}

/* Whether the worker still runs (a dead one stays waitable for report_death). */
static int worker_alive(void *proxy) {
    const Proxy *p = proxy;
    siginfo_t info;
    info.si_pid = 0;
    if (waitid(P_PID, (id_t)p->pid, &info, WEXITED | WNOHANG | WNOWAIT) != 0) return 0;
    return info.si_pid != p->pid;
}

/* Calls that only read the FMU: they keep what was prefetched and let the Gets after a step be learnt. */
static int reads_only(int call) {
    return (call >= CALL_GET_REAL && call <= CALL_GET_STRING) ||
           (call >= CALL_GET_STATUS && call <= CALL_GET_STRING_STATUS);
}

static fmi2Status lost(Proxy *p, const char *function) {
    char text[256];
    snprintf(text, sizeof text, "%s: the isolated FMU process has died earlier; the instance is lost", function);
    log_line(p, fmi2Fatal, "logStatusFatal", text);
    return fmi2Fatal;
}

/* The worker on the CPU this thread runs on (a hand-off on one CPU is a direct switch); when that
 * is refused, both sides spin instead. */
static void keep_worker_here(Proxy *p) {
    const int cpu = sched_getcpu();
    if (cpu == p->worker_cpu || p->worker_cpu == -2 || cpu < 0) return;
    cpu_set_t set;
    CPU_ZERO(&set);
    CPU_SET(cpu, &set);
    if (sched_setaffinity(p->pid, sizeof set, &set) == 0) {
        p->worker_cpu = cpu;
        p->spin.cap_ns = 0;
        p->hdr->worker_spins = 0;
    } else {
        p->worker_cpu = -2; /* not allowed: leave it to the scheduler */
        p->worker_cpu = -1;
        p->hdr->worker_spins = 1;
    }
}

/* One round trip: the deferred Sets, then the call, while the proxy waits. */
static fmi2Status transact(Proxy *p, int call, const char *function) {
    if (p->dead) return lost(p, function);
    if (!reads_only(call)) p->fresh = 0;
    if (call == CALL_DO_STEP) p->stepping = 1;
    else if (!reads_only(call) && !(call >= CALL_SET_REAL && call <= CALL_SET_BOOLEAN)) p->stepping = 0;
    p->hdr->call = call;
    p->hdr->n_sets = p->n_sets;
    p->hdr->n_prefetch = call == CALL_DO_STEP ? p->n_prefetch : 0;
    p->n_sets = 0;
    p->sets_used = 0;
    keep_worker_here(p);
    handoff_post(&p->hdr->request, ++p->seq);
    if (!handoff_wait(&p->hdr->reply, p->seq, &p->spin, PROXY_SLICE_NS, worker_alive, p)) {
        report_death(p, function);
        return fmi2Fatal;
    }
    replay_log(p);
    const fmi2Status st = (fmi2Status)p->hdr->status;
    if (p->hdr->failed_set >= 0) {
        char text[512];
        snprintf(text, sizeof text, "%s, deferred until %s, returned %s: %s was not made",
                 record_function(deferred_set(p, p->hdr->failed_set)), function, status_name(st), function);
        log_line(p, st, st == fmi2Fatal ? "logStatusFatal" : "logStatusError", text);
    } else if (call == CALL_DO_STEP && st <= fmi2Warning) p->fresh = 1;
    return st;
}

static fmi2Status too_large(Proxy *p, const char *function) {
    char text[256];
    snprintf(text, sizeof text, "%s: the arguments do not fit in the isolated FMU's shared block (%u bytes)", function,
             PROXY_PAYLOAD_SIZE);
    log_line(p, fmi2Error, "logStatusError", text);
    return fmi2Error;
}

/* --------------------------------------------------------------------------- the worker process */

/* The real binary and the worker, from <this binary>.target. */
static int read_target(char *binary, size_t binary_size, char *worker, size_t worker_size) {
    Dl_info info;
    char path[4096];
    if (!dladdr((void *)read_target, &info) || !info.dli_fname) return 0;
    snprintf(path, sizeof path, "%s.target", info.dli_fname);
    FILE *f = fopen(path, "r");
    if (!f) return 0;
    int ok = fgets(binary, (int)binary_size, f) && fgets(worker, (int)worker_size, f);
    fclose(f);
    binary[strcspn(binary, "\n")] = worker[strcspn(worker, "\n")] = '\0';
    return ok && binary[0] && worker[0];
}

/* Start the worker with the block on PROXY_SHM_FD. */
static pid_t start_worker(const char *worker, const char *binary, int memfd) {
    char *const argv[] = {(char *)worker, (char *)binary, NULL};
    pid_t pid = fork();
    if (pid == 0) { /* only async-signal-safe calls until exec */
        int m = fcntl(memfd, F_DUPFD, 10);
        if (m < 0 || dup2(m, PROXY_SHM_FD) < 0) _exit(126);
        execv(worker, argv);
        _exit(127);
    }
    return pid;
}

static size_t put_string(unsigned char *at, const char *s) {
    at[0] = s != NULL;
    if (!s) return 1;
    size_t n = strlen(s) + 1;
    memcpy(at + 1, s, n);
    return n + 1;
}

static void free_proxy(Proxy *p) {
    if (p->pid > 0) {
        kill(p->pid, SIGKILL);
        waitpid(p->pid, NULL, 0);
    }
    if (p->shm && p->shm != MAP_FAILED) munmap(p->shm, PROXY_SHM_SIZE);
    free(p->strings);
    free(p->string_values);
    free(p);
}

/* ------------------------------------------------------------------------------- the FMI calls */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean logging) {
    char binary[4096], worker[4096], text[512];
    Proxy *p = calloc(1, sizeof *p);
    if (!p) return NULL;
    if (cb) p->cb = *cb;
    p->worker_cpu = -1;
    snprintf(p->name, sizeof p->name, "%s", name ? name : "");
    if (!read_target(binary, sizeof binary, worker, sizeof worker)) {
        log_line(p, fmi2Error, "logStatusError",
                 "fmi2Instantiate: isolated FMU: no readable <binary>.target beside the proxy");
        free_proxy(p);
        return NULL;
    }
    int memfd = memfd_create("fmi2proxy", MFD_CLOEXEC);
    if (memfd < 0 || ftruncate(memfd, PROXY_SHM_SIZE) != 0 ||
        (p->shm = mmap(NULL, PROXY_SHM_SIZE, PROT_READ | PROT_WRITE, MAP_SHARED, memfd, 0)) == MAP_FAILED) {
        snprintf(text, sizeof text, "fmi2Instantiate: isolated FMU: no shared block (%s)", strerror(errno));
        log_line(p, fmi2Error, "logStatusError", text);
        if (memfd >= 0) close(memfd);
        free_proxy(p);
        return NULL;
    }
    p->hdr = (ProxyHeader *)p->shm;
    p->pid = start_worker(worker, binary, memfd);
    close(memfd);
    if (p->pid < 0) {
        p->pid = 0;
        log_line(p, fmi2Error, "logStatusError", "fmi2Instantiate: isolated FMU: cannot start the worker process");
        free_proxy(p);
        return NULL;
    }
    size_t at = 0;
    unsigned char *payload = proxy_payload(p->shm);
    at += put_string(payload + at, name);
    at += put_string(payload + at, guid);
    put_string(payload + at, resources);
    p->hdr->flag[0] = type;
    p->hdr->flag[1] = visible;
    p->hdr->flag[2] = logging;
    if (transact(p, CALL_INSTANTIATE, "fmi2Instantiate") != fmi2OK) {
        free_proxy(p);
        return NULL;
    }
    return p;
}

void fmi2FreeInstance(fmi2Component c) {
    Proxy *p = c;
    if (!p) return;
    if (!p->dead) transact(p, CALL_FREE_INSTANCE, "fmi2FreeInstance");
    free_proxy(p);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String categories[]) {
    Proxy *p = c;
    size_t at = 0;
    for (size_t k = 0; k < n; k++) {
        if (at + (categories[k] ? strlen(categories[k]) : 0) + 2 > PROXY_PAYLOAD_SIZE)
            return too_large(p, "fmi2SetDebugLogging");
        at += put_string(proxy_payload(p->shm) + at, categories[k]);
    }
    p->hdr->flag[0] = on;
    p->hdr->count[0] = n;
    return transact(p, CALL_SET_DEBUG_LOGGING, "fmi2SetDebugLogging");
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tol_defined, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stop_defined, fmi2Real stop) {
    Proxy *p = c;
    p->hdr->flag[0] = tol_defined;
    p->hdr->flag[1] = stop_defined;
    p->hdr->real[0] = tol;
    p->hdr->real[1] = start;
    p->hdr->real[2] = stop;
    p->time = start;
    return transact(p, CALL_SETUP_EXPERIMENT, "fmi2SetupExperiment");
}

#define SIMPLE_CALL(function, call) \
    fmi2Status fmi2##function(fmi2Component c) { return transact(c, call, "fmi2" #function); }
SIMPLE_CALL(EnterInitializationMode, CALL_ENTER_INITIALIZATION_MODE)
SIMPLE_CALL(ExitInitializationMode, CALL_EXIT_INITIALIZATION_MODE)
SIMPLE_CALL(Terminate, CALL_TERMINATE)
SIMPLE_CALL(Reset, CALL_RESET)
SIMPLE_CALL(CancelStep, CALL_CANCEL_STEP)

/* Value references in, values in (set) or out (get). */
static fmi2Status values_call(Proxy *p, int call, const char *function, const fmi2ValueReference vr[], size_t n,
                              void *values, size_t value_size, int out) {
    if (!proxy_fits(n, value_size, 0)) return too_large(p, function);
    memcpy(proxy_payload(p->shm), vr, n * sizeof *vr);
    p->hdr->count[0] = n;
    if (!out) memcpy(proxy_values(p->shm, n), values, n * value_size);
    fmi2Status st = transact(p, call, function);
    if (out && st <= fmi2Warning) memcpy(values, proxy_values(p->shm, n), n * value_size);
    return st;
}

/* A record of the sets or prefetch area at byte `at`, filled with the call and its value references. */
static ProxyRecord *put_record(unsigned char *at, int call, const fmi2ValueReference vr[], size_t n,
                               size_t value_size) {
    ProxyRecord *r = (ProxyRecord *)at;
    r->call = call;
    r->status = fmi2OK;
    r->n = (uint32_t)n;
    r->size = (uint32_t)proxy_record_size(n, value_size);
    memcpy(proxy_record_vr(r), vr, n * sizeof *vr);
    return r;
}

/* A Set while the instance steps waits in the sets area for the next call; else (or when the area
 * is full) it is sent at once, after those that wait. */
static fmi2Status set_values(Proxy *p, int call, const char *function, const fmi2ValueReference vr[], size_t n,
                             const void *values, size_t value_size) {
    const size_t size = proxy_record_size(n, value_size);
    if (p->dead) return lost(p, function);
    if (!p->stepping || n > UINT32_MAX / 8u || p->sets_used + size > PROXY_SETS_SIZE)
        return values_call(p, call, function, vr, n, (void *)values, value_size, 0);
    ProxyRecord *r = put_record(p->shm + PROXY_SETS_OFFSET + p->sets_used, call, vr, n, value_size);
    memcpy(proxy_record_values(r), values, n * value_size);
    p->sets_used += size;
    p->n_sets++;
    p->fresh = 0;
    return fmi2OK;
}

/* The prefetched record of the same Get, or NULL. */
static ProxyRecord *prefetched_get(Proxy *p, int call, const fmi2ValueReference vr[], size_t n) {
    ProxyRecord *r = (ProxyRecord *)(p->shm + PROXY_PREFETCH_OFFSET);
    for (uint32_t k = 0; k < p->n_prefetch; k++, r = proxy_next_record(r))
        if (r->call == call && r->n == n && memcmp(proxy_record_vr(r), vr, n * sizeof *vr) == 0) return r;
    return NULL;
}

/* A Get: from the block when the worker made it after the latest step, else a round trip; a Get
 * made after a step is learnt, so that the worker makes it after the next step. */
static fmi2Status get_values(Proxy *p, int call, const char *function, const fmi2ValueReference vr[], size_t n,
                             void *values, size_t value_size) {
    ProxyRecord *r = p->fresh ? prefetched_get(p, call, vr, n) : NULL;
    if (r && r->status <= fmi2Warning) {
        memcpy(values, proxy_record_values(r), n * value_size);
        return (fmi2Status)r->status;
    }
    const int learn = p->fresh && !r && p->n_prefetch < MAX_PREFETCH && n <= UINT32_MAX / 8u &&
                      p->prefetch_used + proxy_record_size(n, value_size) <= PROXY_PREFETCH_SIZE;
    const fmi2Status st = values_call(p, call, function, vr, n, values, value_size, 1);
    if (learn && st <= fmi2Warning) {
        r = put_record(p->shm + PROXY_PREFETCH_OFFSET + p->prefetch_used, call, vr, n, value_size);
        r->status = st;
        memcpy(proxy_record_values(r), values, n * value_size);
        p->prefetch_used += r->size;
        p->n_prefetch++;
    }
    return st;
}

#define GET_SET(Type, type)                                                                                  \
    fmi2Status fmi2Get##Type(fmi2Component c, const fmi2ValueReference vr[], size_t n, type value[]) {       \
        return get_values(c, CALL_GET_##type##_ID, "fmi2Get" #Type, vr, n, value, sizeof(type));             \
    }                                                                                                        \
    fmi2Status fmi2Set##Type(fmi2Component c, const fmi2ValueReference vr[], size_t n, const type value[]) { \
        return set_values(c, CALL_SET_##type##_ID, "fmi2Set" #Type, vr, n, value, sizeof(type));             \
    }
#define CALL_GET_fmi2Real_ID    CALL_GET_REAL
#define CALL_SET_fmi2Real_ID    CALL_SET_REAL
#define CALL_GET_fmi2Integer_ID CALL_GET_INTEGER
#define CALL_SET_fmi2Integer_ID CALL_SET_INTEGER
#define CALL_GET_fmi2Boolean_ID CALL_GET_BOOLEAN
#define CALL_SET_fmi2Boolean_ID CALL_SET_BOOLEAN
GET_SET(Real, fmi2Real)
GET_SET(Integer, fmi2Integer)
GET_SET(Boolean, fmi2Boolean)

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String value[]) {
    Proxy *p = c;
    if (!proxy_fits(n, 0, 0)) return too_large(p, "fmi2GetString");
    memcpy(proxy_payload(p->shm), vr, n * sizeof *vr);
    p->hdr->count[0] = n;
    fmi2Status st = transact(p, CALL_GET_STRING, "fmi2GetString");
    if (st > fmi2Warning) return st;
    const unsigned char *in = proxy_values(p->shm, n);
    size_t used = 0;
    for (size_t k = 0; k < n; k++) used += in[used] ? strlen((const char *)in + used + 1) + 2 : 1;
    char *copy = realloc(p->strings, used ? used : 1);
    if (!copy) return fmi2Error;
    p->strings = copy;
    memcpy(copy, in, used);
    for (size_t k = 0, at = 0; k < n; k++) {
        value[k] = copy[at] ? copy + at + 1 : NULL;
        at += copy[at] ? strlen(copy + at + 1) + 2 : 1;
    }
    return st;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String value[]) {
    Proxy *p = c;
    size_t extra = 0;
    for (size_t k = 0; k < n; k++) extra += value[k] ? strlen(value[k]) + 2 : 1;
    if (!proxy_fits(n, 0, extra)) return too_large(p, "fmi2SetString");
    memcpy(proxy_payload(p->shm), vr, n * sizeof *vr);
    unsigned char *out = proxy_values(p->shm, n);
    for (size_t k = 0, at = 0; k < n; k++) at += put_string(out + at, value[k]);
    p->hdr->count[0] = n;
    return transact(p, CALL_SET_STRING, "fmi2SetString");
}

/* An FMU state is the worker's pointer, carried as a number. */
static fmi2Status state_call(Proxy *p, int call, const char *function, fmi2FMUstate *state) {
    p->hdr->state = (uint64_t)(uintptr_t)*state;
    fmi2Status st = transact(p, call, function);
    *state = (fmi2FMUstate)(uintptr_t)p->hdr->state;
    return st;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    return state_call(c, CALL_GET_FMU_STATE, "fmi2GetFMUstate", s);
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    return state_call(c, CALL_SET_FMU_STATE, "fmi2SetFMUstate", &s);
}
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    return state_call(c, CALL_FREE_FMU_STATE, "fmi2FreeFMUstate", s);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size) {
    Proxy *p = c;
    fmi2Status st = state_call(p, CALL_SERIALIZED_FMU_STATE_SIZE, "fmi2SerializedFMUstateSize", &s);
    *size = (size_t)p->hdr->count[0];
    return st;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte bytes[], size_t size) {
    Proxy *p = c;
    if (size > PROXY_PAYLOAD_SIZE) return too_large(p, "fmi2SerializeFMUstate");
    p->hdr->count[0] = size;
    fmi2Status st = state_call(p, CALL_SERIALIZE_FMU_STATE, "fmi2SerializeFMUstate", &s);
    if (st <= fmi2Warning) memcpy(bytes, proxy_payload(p->shm), size);
    return st;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate *s) {
    Proxy *p = c;
    if (size > PROXY_PAYLOAD_SIZE) return too_large(p, "fmi2DeSerializeFMUstate");
    memcpy(proxy_payload(p->shm), bytes, size);
    p->hdr->count[0] = size;
    return state_call(p, CALL_DESERIALIZE_FMU_STATE, "fmi2DeSerializeFMUstate", s);
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference unknown[], size_t nu,
                                        const fmi2ValueReference known[], size_t nk, const fmi2Real dv_known[],
                                        fmi2Real dv_unknown[]) {
    Proxy *p = c;
    if (!proxy_fits(nu + nk, sizeof(fmi2Real), 0)) return too_large(p, "fmi2GetDirectionalDerivative");
    fmi2ValueReference *vr = (fmi2ValueReference *)proxy_payload(p->shm);
    memcpy(vr, unknown, nu * sizeof *vr);
    memcpy(vr + nu, known, nk * sizeof *vr);
    double *v = proxy_values(p->shm, nu + nk);
    memcpy(v, dv_known, nk * sizeof *v);
    p->hdr->count[0] = nu;
    p->hdr->count[1] = nk;
    fmi2Status st = transact(p, CALL_GET_DIRECTIONAL_DERIVATIVE, "fmi2GetDirectionalDerivative");
    if (st <= fmi2Warning) memcpy(dv_unknown, v + nk, nu * sizeof *v);
    return st;
}

static fmi2Status derivatives_call(Proxy *p, int call, const char *function, const fmi2ValueReference vr[], size_t n,
                                   const fmi2Integer order[], fmi2Real *values, int out) {
    if (!proxy_fits(n, sizeof(fmi2Integer) + sizeof(fmi2Real), 8)) return too_large(p, function);
    memcpy(proxy_payload(p->shm), vr, n * sizeof *vr);
    fmi2Integer *o = proxy_values(p->shm, n);
    double *v = (double *)((unsigned char *)o + proxy_align8(n * sizeof *o));
    memcpy(o, order, n * sizeof *o);
    if (!out) memcpy(v, values, n * sizeof *v);
    p->hdr->count[0] = n;
    fmi2Status st = transact(p, call, function);
    if (out && st <= fmi2Warning) memcpy(values, v, n * sizeof *v);
    return st;
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    return derivatives_call(c, CALL_SET_REAL_INPUT_DERIVATIVES, "fmi2SetRealInputDerivatives", vr, n, order,
                            (fmi2Real *)value, 0);
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real value[]) {
    return derivatives_call(c, CALL_GET_REAL_OUTPUT_DERIVATIVES, "fmi2GetRealOutputDerivatives", vr, n, order, value,
                            1);
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_set_prior) {
    Proxy *p = c;
    p->hdr->real[0] = t;
    p->hdr->real[1] = h;
    p->hdr->flag[0] = no_set_prior;
    p->time = t;
    return transact(p, CALL_DO_STEP, "fmi2DoStep");
}

static fmi2Status status_call(Proxy *p, int call, const char *function, fmi2StatusKind kind) {
    p->hdr->flag[0] = kind;
    return transact(p, call, function);
}

/* fmi2Get<Kind>, the worker's answer of type T in the header's `answer` (flag[1] or real[0]). */
#define STATUS_GETTER(Kind, T, call, answer)                                         \
    fmi2Status fmi2Get##Kind(fmi2Component c, const fmi2StatusKind kind, T *value) { \
        fmi2Status st = status_call(c, call, "fmi2Get" #Kind, kind);                 \
        *value = (T)((Proxy *)c)->hdr->answer;                                       \
        return st;                                                                   \
    }

STATUS_GETTER(Status, fmi2Status, CALL_GET_STATUS, flag[1])
STATUS_GETTER(RealStatus, fmi2Real, CALL_GET_REAL_STATUS, real[0])
STATUS_GETTER(IntegerStatus, fmi2Integer, CALL_GET_INTEGER_STATUS, flag[1])
STATUS_GETTER(BooleanStatus, fmi2Boolean, CALL_GET_BOOLEAN_STATUS, flag[1])

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind kind, fmi2String *value) {
    Proxy *p = c;
    fmi2Status st = status_call(p, CALL_GET_STRING_STATUS, "fmi2GetStringStatus", kind);
    char *copy = realloc(p->strings, 4096);
    if (!copy) return fmi2Error;
    p->strings = copy;
    snprintf(copy, 4096, "%s", (const char *)proxy_payload(p->shm));
    *value = copy;
    return st;
}

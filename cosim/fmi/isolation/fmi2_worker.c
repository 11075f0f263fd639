/* The worker process of an isolated FMU: loads the FMU's real binary and runs the calls its proxy
 * (fmi2_proxy.c) forwards over the shared block, one round trip at a time, until the instance is
 * freed or the proxy's process goes away. A round trip is the Set calls the proxy deferred, then
 * the call, then after a successful fmi2DoStep the Get calls the importer makes after a step
 * (protocol.h). A crash here ends this process only; the proxy reports it to the importer.
 *
 *     fmi2_worker BINARY        (started by the proxy, with the shared block on fd 4)
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <unistd.h>

#include "fmi2Functions.h"
#include "handoff.h"
#include "payload.h"
#include "protocol.h"

/* After a reply, the longest spin for the next request before sleeping: long enough for the calls
 * an importer makes back to back, short enough to leave the CPU to the other workers of a system
 * while the others step. */
#define WORKER_SPIN_NS  5000
#define WORKER_SLICE_NS 100000000 /* asking every 0.1 s whether the importer is still there */

static unsigned char *shm;
static ProxyHeader *hdr;

/* One fmi2 function per line of the X-macro list. */
/* clang-format off */
#define FUNCTIONS(X) \
    X(Instantiate) \
    X(FreeInstance) \
    X(SetDebugLogging) \
    X(SetupExperiment) \
    X(EnterInitializationMode) \
    X(ExitInitializationMode) \
    X(Terminate) \
    X(Reset) \
    X(GetReal) \
    X(GetInteger) \
    X(GetBoolean) \
    X(GetString) \
    X(SetReal) \
    X(SetInteger) \
    X(SetBoolean) \
    X(SetString) \
    X(GetFMUstate) \
    X(SetFMUstate) \
    X(FreeFMUstate) \
    X(SerializedFMUstateSize) \
    X(SerializeFMUstate) \
    X(DeSerializeFMUstate) \
    X(GetDirectionalDerivative) \
    X(SetRealInputDerivatives) \
    X(GetRealOutputDerivatives) \
    X(DoStep) \
    X(CancelStep) \
    X(GetStatus) \
    X(GetRealStatus) \
    X(GetIntegerStatus) \
    X(GetBooleanStatus) \
    X(GetStringStatus)
/* clang-format on */

static struct {
#define FIELD(name) fmi2##name##TYPE *name;
    FUNCTIONS(FIELD)
#undef FIELD
} fmu;

/* The FMU's log lines go to the log area, where the proxy replays them through the importer's logger
 * after the call (or after the crash that ended it). */
static void log_to_block(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status, fmi2String category,
                         fmi2String message, ...) {
    char text[4096];
    va_list args;
    (void)env;
    (void)instance;
    va_start(args, message);
    vsnprintf(text, sizeof text, message ? message : "", args);
    va_end(args);
    const char *cat = category ? category : "";
    ProxyLogRecord rec = {status, (uint32_t)strlen(cat) + 1, (uint32_t)strlen(text) + 1};
    size_t need = sizeof rec + rec.category_size + rec.message_size;
    if (hdr->log_used + need > PROXY_LOG_SIZE) {
        hdr->log_dropped++;
        return;
    }
    unsigned char *at = shm + PROXY_HEADER_SIZE + hdr->log_used;
    memcpy(at, &rec, sizeof rec);
    memcpy(at + sizeof rec, cat, rec.category_size);
    memcpy(at + sizeof rec + rec.category_size, text, rec.message_size);
    hdr->log_used += need;
}

static const fmi2CallbackFunctions callbacks = {log_to_block, calloc, free, NULL, NULL};

/* NUL-separated strings in the payload, a leading byte 1 for a string and 0 for a NULL pointer. */
static size_t read_strings(const unsigned char *at, size_t n, const char **out) {
    size_t used = 0;
    for (size_t k = 0; k < n; k++) {
        int present = at[used++];
        out[k] = present ? (const char *)at + used : NULL;
        if (present) used += strlen((const char *)at + used) + 1;
    }
    return used;
}

static fmi2Status instantiate(fmi2Component *c) {
    const char *s[3];
    read_strings(proxy_payload(shm), 3, s);
    *c = fmu.Instantiate(s[0], (fmi2Type)hdr->flag[0], s[1], s[2], &callbacks, hdr->flag[1], hdr->flag[2]);
    return *c ? fmi2OK : fmi2Error;
}

static fmi2Status get_string(fmi2Component c) {
    size_t n = hdr->count[0];
    const fmi2ValueReference *vr = (const fmi2ValueReference *)proxy_payload(shm);
    const char **values = calloc(n ? n : 1, sizeof *values);
    if (!values) return fmi2Error;
    fmi2Status st = fmu.GetString(c, vr, n, values);
    unsigned char *out = proxy_values(shm, n);
    size_t used = 0, room = PROXY_PAYLOAD_SIZE - (size_t)(out - proxy_payload(shm));
    for (size_t k = 0; st <= fmi2Warning && k < n; k++) {
        size_t len = values[k] ? strlen(values[k]) + 1 : 0;
        if (used + 1 + len > room) {
            st = fmi2Error;
            break;
        }
        out[used++] = values[k] != NULL;
        memcpy(out + used, values[k] ? values[k] : "", len);
        used += len;
    }
    free(values);
    return st;
}

static fmi2Status set_string(fmi2Component c) {
    size_t n = hdr->count[0];
    const char **values = calloc(n ? n : 1, sizeof *values);
    if (!values) return fmi2Error;
    read_strings(proxy_values(shm, n), n, values);
    fmi2Status st = fmu.SetString(c, (const fmi2ValueReference *)proxy_payload(shm), n, values);
    free(values);
    return st;
}

static fmi2Status directional_derivative(fmi2Component c) {
    size_t nu = hdr->count[0], nk = hdr->count[1];
    const fmi2ValueReference *unknown = (const fmi2ValueReference *)proxy_payload(shm);
    const fmi2ValueReference *known = unknown + nu;
    double *dv_known = proxy_values(shm, nu + nk);
    return fmu.GetDirectionalDerivative(c, unknown, nu, known, nk, dv_known, dv_known + nk);
}

/* The FMU function a call needs, or NULL when the binary does not export it. */
static void *function_for(int call) {
    void *const table[] = {
        [CALL_INSTANTIATE] = (void *)fmu.Instantiate,
        [CALL_FREE_INSTANCE] = (void *)fmu.FreeInstance,
        [CALL_SET_DEBUG_LOGGING] = (void *)fmu.SetDebugLogging,
        [CALL_SETUP_EXPERIMENT] = (void *)fmu.SetupExperiment,
        [CALL_ENTER_INITIALIZATION_MODE] = (void *)fmu.EnterInitializationMode,
        [CALL_EXIT_INITIALIZATION_MODE] = (void *)fmu.ExitInitializationMode,
        [CALL_TERMINATE] = (void *)fmu.Terminate,
        [CALL_RESET] = (void *)fmu.Reset,
        [CALL_GET_REAL] = (void *)fmu.GetReal,
        [CALL_GET_INTEGER] = (void *)fmu.GetInteger,
        [CALL_GET_BOOLEAN] = (void *)fmu.GetBoolean,
        [CALL_GET_STRING] = (void *)fmu.GetString,
        [CALL_SET_REAL] = (void *)fmu.SetReal,
        [CALL_SET_INTEGER] = (void *)fmu.SetInteger,
        [CALL_SET_BOOLEAN] = (void *)fmu.SetBoolean,
        [CALL_SET_STRING] = (void *)fmu.SetString,
        [CALL_GET_FMU_STATE] = (void *)fmu.GetFMUstate,
        [CALL_SET_FMU_STATE] = (void *)fmu.SetFMUstate,
        [CALL_FREE_FMU_STATE] = (void *)fmu.FreeFMUstate,
        [CALL_SERIALIZED_FMU_STATE_SIZE] = (void *)fmu.SerializedFMUstateSize,
        [CALL_SERIALIZE_FMU_STATE] = (void *)fmu.SerializeFMUstate,
        [CALL_DESERIALIZE_FMU_STATE] = (void *)fmu.DeSerializeFMUstate,
        [CALL_GET_DIRECTIONAL_DERIVATIVE] = (void *)fmu.GetDirectionalDerivative,
        [CALL_SET_REAL_INPUT_DERIVATIVES] = (void *)fmu.SetRealInputDerivatives,
        [CALL_GET_REAL_OUTPUT_DERIVATIVES] = (void *)fmu.GetRealOutputDerivatives,
        [CALL_DO_STEP] = (void *)fmu.DoStep,
        [CALL_CANCEL_STEP] = (void *)fmu.CancelStep,
        [CALL_GET_STATUS] = (void *)fmu.GetStatus,
        [CALL_GET_REAL_STATUS] = (void *)fmu.GetRealStatus,
        [CALL_GET_INTEGER_STATUS] = (void *)fmu.GetIntegerStatus,
        [CALL_GET_BOOLEAN_STATUS] = (void *)fmu.GetBooleanStatus,
        [CALL_GET_STRING_STATUS] = (void *)fmu.GetStringStatus,
    };
    return call > 0 && call < (int)(sizeof table / sizeof table[0]) ? table[call] : NULL;
}

/* One record of the sets or prefetch area: a Set or Get of Reals, Integers or Booleans. */
static fmi2Status record_call(fmi2Component c, ProxyRecord *r) {
    const fmi2ValueReference *vr = proxy_record_vr(r);
    void *values = proxy_record_values(r);
    switch (r->call) {
    case CALL_SET_REAL: return fmu.SetReal(c, vr, r->n, values);
    case CALL_SET_INTEGER: return fmu.SetInteger(c, vr, r->n, values);
    case CALL_SET_BOOLEAN: return fmu.SetBoolean(c, vr, r->n, values);
    case CALL_GET_REAL: return fmu.GetReal(c, vr, r->n, values);
    case CALL_GET_INTEGER: return fmu.GetInteger(c, vr, r->n, values);
    case CALL_GET_BOOLEAN: return fmu.GetBoolean(c, vr, r->n, values);
    default: return fmi2Error;
    }
}

/* The deferred Sets in order, up to the first that fails: the worst status they returned. */
static fmi2Status deferred_sets(fmi2Component c) {
    ProxyRecord *r = (ProxyRecord *)(shm + PROXY_SETS_OFFSET);
    fmi2Status worst = fmi2OK;
    for (uint32_t k = 0; k < hdr->n_sets; k++, r = proxy_next_record(r)) {
        hdr->executing = (int32_t)k;
        const fmi2Status st = record_call(c, r);
        r->status = st;
        if (st > worst) worst = st;
        if (st > fmi2Warning) {
            hdr->failed_set = (int32_t)k;
            break;
        }
    }
    return worst;
}

/* The Gets the importer makes after a step, each with its own status. */
static void prefetch(fmi2Component c) {
    ProxyRecord *r = (ProxyRecord *)(shm + PROXY_PREFETCH_OFFSET);
    hdr->executing = PROXY_EXECUTING_PREFETCH;
    for (uint32_t k = 0; k < hdr->n_prefetch; k++, r = proxy_next_record(r)) r->status = record_call(c, r);
}

static fmi2Status dispatch(fmi2Component *c) {
    if (!function_for(hdr->call)) {
        log_to_block(NULL, NULL, fmi2Error, "logStatusError",
                     "isolated FMU: the binary does not export the function of call %d", hdr->call);
        return fmi2Error;
    }
    const fmi2ValueReference *vr = (const fmi2ValueReference *)proxy_payload(shm);
    void *values = proxy_values(shm, hdr->count[0]);
    fmi2FMUstate state = (fmi2FMUstate)(uintptr_t)hdr->state;
    fmi2Status st;
    switch (hdr->call) {
    case CALL_INSTANTIATE: return instantiate(c);
    case CALL_FREE_INSTANCE:
        fmu.FreeInstance(*c);
        *c = NULL;
        return fmi2OK;
    case CALL_SET_DEBUG_LOGGING: {
        size_t n = hdr->count[0];
        const char **cats = calloc(n ? n : 1, sizeof *cats);
        if (!cats) return fmi2Error;
        read_strings(proxy_payload(shm), n, cats);
        st = fmu.SetDebugLogging(*c, hdr->flag[0], n, cats);
        free(cats);
        return st;
    }
    case CALL_SETUP_EXPERIMENT:
        return fmu.SetupExperiment(*c, hdr->flag[0], hdr->real[0], hdr->real[1], hdr->flag[1], hdr->real[2]);
    case CALL_ENTER_INITIALIZATION_MODE: return fmu.EnterInitializationMode(*c);
    case CALL_EXIT_INITIALIZATION_MODE: return fmu.ExitInitializationMode(*c);
    case CALL_TERMINATE: return fmu.Terminate(*c);
    case CALL_RESET: return fmu.Reset(*c);
    case CALL_GET_REAL: return fmu.GetReal(*c, vr, hdr->count[0], values);
    case CALL_GET_INTEGER: return fmu.GetInteger(*c, vr, hdr->count[0], values);
    case CALL_GET_BOOLEAN: return fmu.GetBoolean(*c, vr, hdr->count[0], values);
    case CALL_GET_STRING: return get_string(*c);
    case CALL_SET_REAL: return fmu.SetReal(*c, vr, hdr->count[0], values);
    case CALL_SET_INTEGER: return fmu.SetInteger(*c, vr, hdr->count[0], values);
    case CALL_SET_BOOLEAN: return fmu.SetBoolean(*c, vr, hdr->count[0], values);
    case CALL_SET_STRING: return set_string(*c);
    case CALL_GET_FMU_STATE:
        st = fmu.GetFMUstate(*c, &state);
        hdr->state = (uint64_t)(uintptr_t)state;
        return st;
    case CALL_SET_FMU_STATE: return fmu.SetFMUstate(*c, state);
    case CALL_FREE_FMU_STATE:
        st = fmu.FreeFMUstate(*c, &state);
        hdr->state = (uint64_t)(uintptr_t)state;
        return st;
    case CALL_SERIALIZED_FMU_STATE_SIZE: {
        size_t size = 0;
        st = fmu.SerializedFMUstateSize(*c, state, &size);
        hdr->count[0] = size;
        return st;
    }
    case CALL_SERIALIZE_FMU_STATE:
        if (hdr->count[0] > PROXY_PAYLOAD_SIZE) return fmi2Error;
        return fmu.SerializeFMUstate(*c, state, (fmi2Byte *)proxy_payload(shm), hdr->count[0]);
    case CALL_DESERIALIZE_FMU_STATE:
        st = fmu.DeSerializeFMUstate(*c, (const fmi2Byte *)proxy_payload(shm), hdr->count[0], &state);
        hdr->state = (uint64_t)(uintptr_t)state;
        return st;
    case CALL_GET_DIRECTIONAL_DERIVATIVE: return directional_derivative(*c);
    case CALL_SET_REAL_INPUT_DERIVATIVES:
    case CALL_GET_REAL_OUTPUT_DERIVATIVES: {
        size_t n = hdr->count[0];
        const fmi2Integer *order = proxy_values(shm, n);
        double *v = (double *)((unsigned char *)order + proxy_align8(n * sizeof(fmi2Integer)));
        return hdr->call == CALL_SET_REAL_INPUT_DERIVATIVES ? fmu.SetRealInputDerivatives(*c, vr, n, order, v)
                                                            : fmu.GetRealOutputDerivatives(*c, vr, n, order, v);
    }
    case CALL_DO_STEP: return fmu.DoStep(*c, hdr->real[0], hdr->real[1], hdr->flag[0]);
    case CALL_CANCEL_STEP: return fmu.CancelStep(*c);
    case CALL_GET_STATUS: {
        fmi2Status value = fmi2OK;
        st = fmu.GetStatus(*c, (fmi2StatusKind)hdr->flag[0], &value);
        hdr->flag[1] = value;
        return st;
    }
    case CALL_GET_REAL_STATUS: return fmu.GetRealStatus(*c, (fmi2StatusKind)hdr->flag[0], &hdr->real[0]);
    case CALL_GET_INTEGER_STATUS: {
        fmi2Integer value = 0;
        st = fmu.GetIntegerStatus(*c, (fmi2StatusKind)hdr->flag[0], &value);
        hdr->flag[1] = value;
        return st;
    }
    case CALL_GET_BOOLEAN_STATUS: {
        fmi2Boolean value = fmi2False;
        st = fmu.GetBooleanStatus(*c, (fmi2StatusKind)hdr->flag[0], &value);
        hdr->flag[1] = value;
        return st;
    }
    case CALL_GET_STRING_STATUS: {
        fmi2String value = NULL;
        st = fmu.GetStringStatus(*c, (fmi2StatusKind)hdr->flag[0], &value);
        snprintf((char *)proxy_payload(shm), 4096, "%s", value ? value : "");
        return st;
    }
    default: return fmi2Error;
    }
}

/* One round trip: the deferred Sets, the call (unless a Set failed), the Gets after a step. */
static fmi2Status serve(fmi2Component *c) {
    hdr->failed_set = -1;
    if (hdr->call != CALL_INSTANTIATE && !*c) return fmi2Error;
    const fmi2Status sets = hdr->n_sets ? deferred_sets(*c) : fmi2OK;
    if (sets > fmi2Warning) return sets;
    hdr->executing = PROXY_EXECUTING_CALL;
    fmi2Status st = dispatch(c);
    if (hdr->call == CALL_DO_STEP && st <= fmi2Warning) prefetch(*c);
    return st > sets ? st : sets;
}

static pid_t importer;
static int importer_alive(void *unused) {
    (void)unused;
    return getppid() == importer;
}

int main(int argc, char **argv) {
    if (argc != 2) {
        fprintf(stderr, "usage: fmi2_worker BINARY (started by an isolated FMU's proxy)\n");
        return 2;
    }
    /* Ctrl-C is the importer's to handle: it stops between calls and frees this instance. When the
     * importer dies, this worker is handed to another parent and ends within a wait slice (no
     * parent-death signal: that follows the thread that started the worker, and importers may
     * instantiate on a thread that ends before the instance does). */
    signal(SIGINT, SIG_IGN);
    importer = getppid();
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "fmi2_worker: cannot load %s: %s\n", argv[1], dlerror());
        return 3;
    }
#define RESOLVE(name) *(void **)&fmu.name = dlsym(lib, "fmi2" #name);
    FUNCTIONS(RESOLVE)
#undef RESOLVE
    if (!fmu.Instantiate || !fmu.DoStep) {
        fprintf(stderr, "fmi2_worker: %s is not an FMI 2.0 binary (no fmi2Instantiate/fmi2DoStep)\n", argv[1]);
        return 3;
    }
    shm = mmap(NULL, PROXY_SHM_SIZE, PROT_READ | PROT_WRITE, MAP_SHARED, PROXY_SHM_FD, 0);
    if (shm == MAP_FAILED) {
        perror("fmi2_worker: mmap");
        return 3;
    }
    hdr = (ProxyHeader *)shm;
    fmi2Component c = NULL;
    HandoffSpin spin = handoff_spin(WORKER_SPIN_NS);
    for (uint32_t seq = 1;; seq++) {
        HandoffSpin none = {0, 0};
        if (!handoff_wait(&hdr->request, seq, hdr->worker_spins ? &spin : &none, WORKER_SLICE_NS, importer_alive, NULL))
            break;
        const int call = hdr->call;
        hdr->status = serve(&c);
        handoff_post(&hdr->reply, seq);
        if (call == CALL_FREE_INSTANCE) break;
    }
    return 0;
}

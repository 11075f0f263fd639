/* The wire between an isolated FMU's proxy (fmi2_proxy.c, loaded by the importer in place of the
 * FMU's binary) and its worker process (fmi2_worker.c, which loads the real binary).
 *
 * One shared memory block per instance: a header with the call and its scalar arguments, a log
 * area the worker appends the FMU's log lines to, a payload area for the call's arrays (value
 * references, values, strings, serialized states), and two areas laid out for a communication
 * step (payload.h's records): the Set calls the proxy deferred until the next call, which the
 * worker makes first, and the Get calls the importer makes after each step, which the worker
 * makes right after fmi2DoStep so that the proxy answers them from the block. So a step costs one
 * round trip: inputs, doStep and outputs together.
 *
 * A round trip is a sequence number in the header's request word, then the same number in its
 * reply word (handoff.h: spin briefly, then futex). The proxy keeps the worker on the CPU the
 * importer runs on, so that a round trip is two switches on one CPU rather than the wake-up of
 * another (slow on a VM, and on a loaded machine the other CPU is someone else's); only when it
 * cannot do both sides spin. The waiting side also watches the other process: a worker that died
 * is seen within one futex slice, in the call that killed it, and the log lines written before it
 * are still in the block. */
#ifndef FMI2_PROXY_PROTOCOL_H
#define FMI2_PROXY_PROTOCOL_H

#include <stdint.h>

enum ProxyCall {
    CALL_INSTANTIATE = 1,
    CALL_FREE_INSTANCE,
    CALL_SET_DEBUG_LOGGING,
    CALL_SETUP_EXPERIMENT,
    CALL_ENTER_INITIALIZATION_MODE,
    CALL_EXIT_INITIALIZATION_MODE,
    CALL_TERMINATE,
    CALL_RESET,
    CALL_GET_REAL,
    CALL_GET_INTEGER,
    CALL_GET_BOOLEAN,
    CALL_GET_STRING,
    CALL_SET_REAL,
    CALL_SET_INTEGER,
    CALL_SET_BOOLEAN,
    CALL_SET_STRING,
    CALL_GET_FMU_STATE,
    CALL_SET_FMU_STATE,
    CALL_FREE_FMU_STATE,
    CALL_SERIALIZED_FMU_STATE_SIZE,
    CALL_SERIALIZE_FMU_STATE,
    CALL_DESERIALIZE_FMU_STATE,
    CALL_GET_DIRECTIONAL_DERIVATIVE,
    CALL_SET_REAL_INPUT_DERIVATIVES,
    CALL_GET_REAL_OUTPUT_DERIVATIVES,
    CALL_DO_STEP,
    CALL_CANCEL_STEP,
    CALL_GET_STATUS,
    CALL_GET_REAL_STATUS,
    CALL_GET_INTEGER_STATUS,
    CALL_GET_BOOLEAN_STATUS,
    CALL_GET_STRING_STATUS
};

/* What the worker is doing, for the report of a crash (ProxyHeader.executing). */
#define PROXY_EXECUTING_CALL     (-1) /* the call itself */
#define PROXY_EXECUTING_PREFETCH (-2) /* the Gets after a step; k >= 0: deferred Set k */

typedef struct {
    uint32_t request;         /* the proxy's sequence number << 1, | 1 while the worker sleeps on it */
    uint32_t pad_request[15]; /* request and reply on cache lines of their own */
    uint32_t reply;           /* the worker's: the number of the request it finished << 1, | 1 while the proxy sleeps */
    uint32_t pad_reply[15];
    int32_t call;      /* enum ProxyCall */
    int32_t status;    /* the worker's reply: the fmi2Status the FMU returned */
    int32_t flag[4];   /* Booleans, the FMU type, a status kind, an Integer or Boolean reply */
    double real[3];    /* time, tolerance, stop time, step size; a Real reply */
    uint64_t count[3]; /* array lengths, sizes */
    uint64_t state;    /* an FMU state: the worker's pointer, opaque to the proxy */
    uint64_t log_used; /* bytes of log records in the log area */
    uint64_t log_dropped;
    uint32_t n_sets;      /* deferred Set records in the sets area, made before the call */
    uint32_t n_prefetch;  /* Get records in the prefetch area, made after a successful fmi2DoStep */
    int32_t executing;    /* PROXY_EXECUTING_*, or the deferred Set being made */
    int32_t failed_set;   /* the deferred Set whose status stopped the call, or -1 */
    int32_t worker_spins; /* whether the worker may spin for the next request (not on the proxy's CPU) */
} ProxyHeader;

/* A log record in the log area: this header, then category and message, each NUL-terminated. */
typedef struct {
    int32_t status;
    uint32_t category_size; /* with its NUL */
    uint32_t message_size;  /* with its NUL */
} ProxyLogRecord;

/* Reserved, not touched: only used pages cost memory. */
#define PROXY_HEADER_SIZE     4096u
#define PROXY_LOG_SIZE        (256u * 1024u)
#define PROXY_PAYLOAD_OFFSET  (PROXY_HEADER_SIZE + PROXY_LOG_SIZE)
#define PROXY_PAYLOAD_SIZE    (64u * 1024u * 1024u - PROXY_PAYLOAD_OFFSET)
#define PROXY_SETS_OFFSET     (64u * 1024u * 1024u)
#define PROXY_SETS_SIZE       (16u * 1024u * 1024u)
#define PROXY_PREFETCH_OFFSET (PROXY_SETS_OFFSET + PROXY_SETS_SIZE)
#define PROXY_PREFETCH_SIZE   (16u * 1024u * 1024u)
#define PROXY_SHM_SIZE        (PROXY_PREFETCH_OFFSET + PROXY_PREFETCH_SIZE)

/* The worker's file descriptor of the block, as the proxy hands it over at exec. */
#define PROXY_SHM_FD 4

#endif

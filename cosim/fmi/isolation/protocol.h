/* The wire between an isolated FMU's proxy (fmi2_proxy.c, loaded by the importer in place of the
 * FMU's binary) and its worker process (fmi2_worker.c, which loads the real binary).
 *
 * One shared memory block per instance: a header with the call and its scalar arguments, a log
 * area the worker appends the FMU's log lines to, and a payload area for arrays (value references,
 * values, strings, serialized states). A call is one byte each way over a socket pair; when the
 * worker dies the proxy's read returns end-of-file, so a crash is seen at once, in the call that
 * caused it, and the log lines written before it are still in the shared block. */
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

typedef struct {
    int32_t call;      /* enum ProxyCall */
    int32_t status;    /* the worker's reply: the fmi2Status the FMU returned */
    int32_t flag[4];   /* Booleans, the FMU type, a status kind, an Integer or Boolean reply */
    double real[3];    /* time, tolerance, stop time, step size; a Real reply */
    uint64_t count[3]; /* array lengths, sizes */
    uint64_t state;    /* an FMU state: the worker's pointer, opaque to the proxy */
    uint64_t log_used; /* bytes of log records in the log area */
    uint64_t log_dropped;
} ProxyHeader;

/* A log record in the log area: this header, then category and message, each NUL-terminated. */
typedef struct {
    int32_t status;
    uint32_t category_size; /* with its NUL */
    uint32_t message_size;  /* with its NUL */
} ProxyLogRecord;

#define PROXY_HEADER_SIZE    4096u
#define PROXY_LOG_SIZE       (256u * 1024u)
#define PROXY_SHM_SIZE       (64u * 1024u * 1024u) /* reserved, not touched: only used pages cost memory */
#define PROXY_PAYLOAD_OFFSET (PROXY_HEADER_SIZE + PROXY_LOG_SIZE)
#define PROXY_PAYLOAD_SIZE   (PROXY_SHM_SIZE - PROXY_PAYLOAD_OFFSET)

/* The worker's file descriptors, as the proxy hands them over at exec. */
#define PROXY_SOCKET_FD 3
#define PROXY_SHM_FD    4

#endif

/* Where the arrays of a proxied call go in the shared block: in the payload area, value references
 * first, then the values 8-byte aligned; in the sets and prefetch areas, one record per Set or Get
 * call of Reals, Integers or Booleans. Shared by the proxy and the worker so both read the same
 * layout. */
#ifndef FMI2_PROXY_PAYLOAD_H
#define FMI2_PROXY_PAYLOAD_H

#include <stddef.h>
#include <stdint.h>

#include "protocol.h"

static inline size_t proxy_align8(size_t n) { return (n + 7u) & ~(size_t)7u; }

static inline unsigned char *proxy_payload(unsigned char *shm) { return shm + PROXY_PAYLOAD_OFFSET; }

/* The values after nvr value references of 4 bytes. */
static inline void *proxy_values(unsigned char *shm, size_t nvr) {
    return proxy_payload(shm) + proxy_align8(nvr * sizeof(uint32_t));
}

/* Do nvr references plus nvr values of value_size bytes (plus extra bytes) fit in the payload? */
static inline int proxy_fits(size_t nvr, size_t value_size, size_t extra) {
    if (nvr > PROXY_PAYLOAD_SIZE / 16u || extra > PROXY_PAYLOAD_SIZE) return 0;
    return proxy_align8(nvr * sizeof(uint32_t)) + nvr * value_size + extra <= PROXY_PAYLOAD_SIZE;
}

/* One Set or Get call in the sets or prefetch area: this header, n value references, n values
 * (8-byte aligned); the next record follows at `size` bytes. */
typedef struct {
    int32_t call;   /* CALL_SET_REAL .. CALL_SET_BOOLEAN, CALL_GET_REAL .. CALL_GET_BOOLEAN */
    int32_t status; /* what the FMU returned for it (the worker writes it) */
    uint32_t n;
    uint32_t size;
} ProxyRecord;

/* Bytes of one value of a record's call: fmi2Real, or fmi2Integer and fmi2Boolean (int). */
static inline size_t proxy_value_size(int call) {
    return call == CALL_GET_REAL || call == CALL_SET_REAL ? sizeof(double) : sizeof(int);
}

static inline size_t proxy_record_size(size_t n, size_t value_size) {
    return sizeof(ProxyRecord) + proxy_align8(n * sizeof(uint32_t)) + proxy_align8(n * value_size);
}

static inline uint32_t *proxy_record_vr(ProxyRecord *r) { return (uint32_t *)(r + 1); }

static inline void *proxy_record_values(ProxyRecord *r) {
    return (unsigned char *)(r + 1) + proxy_align8(r->n * sizeof(uint32_t));
}

static inline ProxyRecord *proxy_next_record(ProxyRecord *r) { return (ProxyRecord *)((unsigned char *)r + r->size); }

#endif

/* Where the arrays of a proxied call go in the shared block's payload area: value references
 * first, then the values 8-byte aligned. Shared by the proxy and the worker so both read the same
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

#endif

/* TestTypes: for every FMI 3.0 type T, y_T from the input u_T and the parameter k_T by the rule that
 * variables.toml states above the type's tables, exactly in the type; n_steps counts the steps. */
#include <string.h>

#include "fmu_instance.h"

FmuStatus model_apply_parameters(ModelInstance *m) {
    (void)m; /* every value of every type is valid; the core refused non-finite floats and non-items */
    return FMU_OK;
}

/* y = u + k modulo 2^bits: the sum is taken in the unsigned type of that width, where C defines the
 * wrap-around, and converted back to the signed type as two's complement (C99 6.3.1.3 leaves that
 * conversion to the compiler; gcc, clang and MSVC all take the bits as they are). */
#define WRAPPING_SUM(storage, T, UT) \
    d->storage[VR_y_##T] = (storage##_t)(UT)((UT)d->storage[VR_u_##T] + (UT)d->storage[VR_k_##T])
typedef int8_t i8_t;
typedef uint8_t u8_t;
typedef int16_t i16_t;
typedef uint16_t u16_t;
typedef int i_t;
typedef uint32_t u32_t;
typedef int64_t i64_t;
typedef uint64_t u64_t;

static void numbers(InstanceData *d) {
    d->f32[VR_y_Float32] = (float)(d->f32[VR_u_Float32] * d->f32[VR_k_Float32]);
    d->r[VR_y_Float64] = d->r[VR_u_Float64] * d->r[VR_k_Float64];
    WRAPPING_SUM(i8, Int8, uint8_t);
    WRAPPING_SUM(u8, UInt8, uint8_t);
    WRAPPING_SUM(i16, Int16, uint16_t);
    WRAPPING_SUM(u16, UInt16, uint16_t);
    WRAPPING_SUM(i, Int32, unsigned);
    WRAPPING_SUM(u32, UInt32, uint32_t);
    WRAPPING_SUM(i64, Int64, uint64_t);
    WRAPPING_SUM(u64, UInt64, uint64_t);
    d->b[VR_y_Boolean] = d->b[VR_u_Boolean] != d->b[VR_k_Boolean];
}

/* y_matrix (3 x 2) = the transpose of u_matrix (2 x 3), both row-major. */
static void transpose(InstanceData *d) {
    for (int i = 0; i < 2; i++)
        for (int j = 0; j < 3; j++) d->r[VR_y_matrix + 2 * j + i] = d->r[VR_u_matrix + 3 * i + j];
}

/* ramp[i] = i * t for the first n elements (n, the structural parameter, is at most its max, for which
 * the array has room; the core checked it). */
static void ramp(InstanceData *d, double t) {
    for (uint64_t i = 0; i < d->u64[VR_n]; i++) d->r[VR_ramp + i] = (double)(i + 1) * t;
}

/* The item after u in Gear's declaration order; after the last, k. */
static void next_item(InstanceData *d) {
    size_t n, j = 0;
    const int64_t *items = fmu_enumeration_items(VR_u_Enumeration, &n);
    while (j < n && items[j] != d->i64[VR_u_Enumeration]) j++;
    d->i64[VR_y_Enumeration] = j + 1 < n ? items[j + 1] : d->i64[VR_k_Enumeration];
}

/* y = k followed by u. */
static FmuStatus concatenation(ModelInstance *m) {
    const size_t nk = strlen(m->s[VR_k_String]), nu = strlen(m->s[VR_u_String]);
    char *y = fmu_calloc(m, nk + nu + 1, 1);
    FmuStatus status;
    if (!y) return fmu_out_of_memory(m);
    memcpy(y, m->s[VR_k_String], nk);
    memcpy(y + nk, m->s[VR_u_String], nu);
    status = fmu_store_string(m, VR_y_String, y);
    fmu_free(m, y);
    return status;
}

/* y = each byte of u xored with the byte of k at its index modulo k's length (u for an empty k). */
static FmuStatus masked_bytes(ModelInstance *m) {
    const FmuBytes *u = &m->bin[VR_u_Binary], *k = &m->bin[VR_k_Binary];
    unsigned char *y = fmu_calloc(m, u->size + 1, 1);
    FmuStatus status;
    if (!y) return fmu_out_of_memory(m);
    for (size_t j = 0; j < u->size; j++) y[j] = (unsigned char)(u->data[j] ^ (k->size ? k->data[j % k->size] : 0u));
    status = fmu_store_binary(m, VR_y_Binary, y, u->size);
    fmu_free(m, y);
    return status;
}

/* Every output at time t from the values now set. */
static FmuStatus outputs_at(ModelInstance *m, double t) {
    FmuStatus status;
    ramp(&m->data, t);
    numbers(&m->data);
    transpose(&m->data);
    next_item(&m->data);
    m->data.u64[VR_n_steps] = m->data.model.n_steps;
    status = concatenation(m);
    return status == FMU_OK ? masked_bytes(m) : status;
}

FmuStatus model_outputs(ModelInstance *m) { return outputs_at(m, m->data.time); }

FmuStatus model_initialize(ModelInstance *m) {
    m->data.model.n_steps = 0;
    return outputs_at(m, m->data.time);
}

FmuStatus model_step(ModelInstance *m, double t, double h) {
    m->data.model.n_steps++;
    return outputs_at(m, t + h); /* the core moves the time to t + h after the step */
}

/* The monolithic program's view of one model (see monolithic.h), compiled once per model with
 *   -DPART=<Model>  -Dmodel_step=<Model>_model_step ... -Dfmu_log=<Model>_fmu_log ...
 * It supplies what the model's code calls besides its own functions (logging, fmu_require,
 * memory) the way the FMU core (fmu_core.c) does, minus everything FMI: no state machine, no checks
 * on set. */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmu_instance.h"
#include "monolithic.h"

/* a count as an object, not a literal: `k < 0` loops for models without Strings must not warn */
static const size_t n_strings = NUM_STRING;

#define CAT2(a, b) a##b
#define CAT(a, b)  CAT2(a, b)
#define STR2(a)    #a
#define STR(a)     STR2(a)

void fmu_log(const ModelInstance *m, FmuStatus status, unsigned category, const char *fmt, ...) {
    va_list args;
    if (!(m->log_mask & category)) return;
    fprintf(stderr, "[%s %s] status %d: ", STR(PART), m->name, (int)status);
    va_start(args, fmt);
    vfprintf(stderr, fmt, args);
    va_end(args);
    fputc('\n', stderr);
}

/* Value references are the indices of the model's Real array; the names live in the FMU's
 * modelDescription.xml, which the Python side of the monolithic run reads. */
const char *fmu_real_name(unsigned vr) {
    (void)vr;
    return "Real variable";
}

FmuStatus fmu_require(const ModelInstance *m, int condition, unsigned vr, const char *why) {
    if (condition) return FMU_OK;
    fmu_error(m, "Real variable with value reference %u = %.17g: %s", vr, m->data.r[vr], why);
    return FMU_ERROR;
}

void *fmu_calloc(const ModelInstance *m, size_t count, size_t size) {
    (void)m;
    return calloc(count, size);
}

void fmu_free(const ModelInstance *m, void *p) {
    (void)m;
    free(p);
}

static void *create(const char *instance_name) {
    ModelInstance *m = calloc(1, sizeof *m);
    int ok = m != NULL;
    if (m) m->name = strdup(instance_name);
    for (size_t k = 0; ok && k < n_strings; k++) ok = (m->s[k] = strdup("")) != NULL;
    if (!ok || !m->name) {
        if (m) {
            for (size_t k = 0; k < n_strings; k++) free(m->s[k]);
            free(m->name);
        }
        free(m);
        return NULL;
    }
    m->resource_location = NULL;
    m->log_mask = LOG_ERROR | LOG_WARNING;
    m->data.state = STATE_STEP_COMPLETE;
    m->function = "model_step"; /* what the model's log lines name as the call */
    return m;
}

static void destroy(void *instance) {
    ModelInstance *m = instance;
    if (!m) return;
    for (size_t k = 0; k < n_strings; k++) free(m->s[k]);
    free(m->name);
    free(m);
}

static double *reals(void *m) { return ((ModelInstance *)m)->data.r; }
static int *integers(void *m) { return ((ModelInstance *)m)->data.i; }
static int *booleans(void *m) { return ((ModelInstance *)m)->data.b; }

static int set_string(void *instance, unsigned vr, const char *value) {
    ModelInstance *m = instance;
    char *copy;
    if (vr >= n_strings || !(copy = strdup(value))) return 1;
    free(m->s[vr]);
    m->s[vr] = copy;
    return 0;
}

static int apply_parameters(void *m) { return model_apply_parameters(m); }
static int initialize(void *m) { return model_initialize(m); }

static int step(void *instance, double t, double h) {
    ModelInstance *m = instance;
    const FmuStatus status = model_step(m, t, h);
    if (status == FMU_OK || status == FMU_WARNING) m->data.time = t + h;
    return status;
}

const MonoModel CAT(PART, _mono) = {STR(PART),  NUM_REAL,         NUM_INTEGER, NUM_BOOLEAN, NUM_STRING,
                                    create,     destroy,          reals,       integers,    booleans,
                                    set_string, apply_parameters, initialize,  step};

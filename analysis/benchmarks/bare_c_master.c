/* The bare C master (the benchmark's floor): a bare C program that runs a co-simulation plan on the FMUs' own binaries.
 *
 *     bare_c_master PLAN RECORD_OUT      (PLAN written by analysis/benchmarks/plan.py)
 *
 * It dlopens the unzipped FMU binaries, instantiates every instance with the parameters of the
 * system file, initializes exactly as the Python master does (outputs passed to inputs until
 * nothing changes), then runs the master's own op table with cosim_loop.c: doStep/get/set called
 * directly, no Python anywhere. It is the lower bound of what any master can cost on these FMUs.
 * The samples go to RECORD_OUT as raw doubles, each sampler's rows x columns in C order, sampler
 * after sampler (plan.py writes one: its recorder's); one JSON line on stdout gives the loop's wall
 * time, the rows written and the status.
 */
#define _POSIX_C_SOURCE 199309L
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "cosim_loop.h"
#include "plan_reader.h"
#include "fmi2Functions.h"

typedef struct {
    char name[256], library[PLAN_MAX_TOKEN], guid[256], resources[PLAN_MAX_TOKEN];
    void *dll;
    fmi2Component c;
    fmi2SetupExperimentTYPE *setup;
    fmi2EnterInitializationModeTYPE *enter;
    fmi2ExitInitializationModeTYPE *exit_init;
    fmi2TerminateTYPE *terminate;
    fmi2FreeInstanceTYPE *free_instance;
    fmi2SetStringTYPE *set_string;
    void *get[3], *set[3]; /* Real, Integer, Boolean */
} Instance;

/* Everything read from the plan; all arrays on the heap, owned here. */
typedef struct {
    PlanReader in; /* the plan file being read */
    double dt, stop_time;
    int64_t stop_ticks, period, n_offsets, n_ops, n_inst, n_get, n_set, n_samplers;
    int64_t init_passes, buffer_size[3];
    int64_t *offsets, *op_start, *step_ticks, *get_start, *set_start;
    int32_t *ops;
    Instance *inst;
    void **components;
    cosim_do_step_fn *do_step;
    CosimTransfer *gets, *sets;
    CosimSampler *samplers;
    void *buffer[3];
} Plan;

static void *symbol(Plan *p, Instance *in, const char *name) {
    void *s = dlsym(in->dll, name);
    if (!s) plan_die(&p->in, "%s: no symbol %s", in->library, name);
    return s;
}

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    (void)env;
    fprintf(stderr, "[%s] status %d [%s] %s\n", instance, (int)status, category, message);
}

static void instantiate(Plan *p, Instance *in) {
    static const char *const get_names[] = {"fmi2GetReal", "fmi2GetInteger", "fmi2GetBoolean"};
    static const char *const set_names[] = {"fmi2SetReal", "fmi2SetInteger", "fmi2SetBoolean"};
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2InstantiateTYPE *make;
    in->dll = dlopen(in->library, RTLD_NOW | RTLD_LOCAL);
    if (!in->dll) plan_die(&p->in, "dlopen %s: %s", in->library, dlerror());
    make = (fmi2InstantiateTYPE *)symbol(p, in, "fmi2Instantiate");
    in->setup = (fmi2SetupExperimentTYPE *)symbol(p, in, "fmi2SetupExperiment");
    in->enter = (fmi2EnterInitializationModeTYPE *)symbol(p, in, "fmi2EnterInitializationMode");
    in->exit_init = (fmi2ExitInitializationModeTYPE *)symbol(p, in, "fmi2ExitInitializationMode");
    in->terminate = (fmi2TerminateTYPE *)symbol(p, in, "fmi2Terminate");
    in->free_instance = (fmi2FreeInstanceTYPE *)symbol(p, in, "fmi2FreeInstance");
    in->set_string = (fmi2SetStringTYPE *)symbol(p, in, "fmi2SetString");
    for (int k = 0; k < 3; k++) {
        in->get[k] = symbol(p, in, get_names[k]);
        in->set[k] = symbol(p, in, set_names[k]);
    }
    /* the FMU copies the callback struct at instantiation (fmi2_layer.c), so a local is fine */
    in->c = make(in->name, fmi2CoSimulation, in->guid, in->resources, &cb, fmi2False, fmi2False);
    if (!in->c) plan_die(&p->in, "fmi2Instantiate of %s failed", in->name);
}

static void parameter(Plan *p) {
    Instance *in = &p->inst[plan_integer(&p->in)];
    const int type = plan_type(&p->in);
    const fmi2ValueReference vr = (fmi2ValueReference)plan_integer(&p->in);
    int status;
    if (type == 0) {
        const double v = plan_real(&p->in);
        status = ((fmi2SetRealTYPE *)in->set[0])(in->c, &vr, 1, &v);
    } else {
        const int v = (int)plan_integer(&p->in);
        status = ((fmi2SetIntegerTYPE *)in->set[type])(in->c, &vr, 1, &v);
    }
    if (status > fmi2Warning) plan_die(&p->in, "%s: setting parameter vr %u failed (status %d)", in->name, vr, status);
}

static void string_parameter(Plan *p) {
    Instance *in = &p->inst[plan_integer(&p->in)];
    const fmi2ValueReference vr = (fmi2ValueReference)plan_integer(&p->in);
    char value[PLAN_MAX_TOKEN];
    const char *v = value;
    plan_hex_string(&p->in, value);
    if (in->set_string(in->c, &vr, 1, &v) > fmi2Warning)
        plan_die(&p->in, "%s: setting string vr %u failed", in->name, vr);
}

static unsigned *vr_list(Plan *p, int64_t n) {
    unsigned *vr = plan_alloc(&p->in, n, sizeof *vr);
    for (int64_t k = 0; k < n; k++) vr[k] = (unsigned)plan_integer(&p->in);
    return vr;
}

static int64_t *int_list(Plan *p, int64_t n) {
    int64_t *x = plan_alloc(&p->in, n, sizeof *x);
    for (int64_t k = 0; k < n; k++) x[k] = plan_integer(&p->in);
    return x;
}

static size_t elem_size(int type) { return type == 0 ? sizeof(double) : sizeof(int); }

/* get INST TYPE START N VR... : into the value buffer at START */
static void get_group(Plan *p, CosimTransfer *g) {
    const int64_t i = plan_integer(&p->in);
    const int type = plan_type(&p->in);
    const int64_t start = plan_integer(&p->in);
    g->instance = (int32_t)i;
    g->n = plan_integer(&p->in);
    g->vr = vr_list(p, g->n);
    g->kind = type == 0 ? COSIM_REAL : COSIM_INT;
    g->fn = p->inst[i].get[type];
    g->component = p->inst[i].c;
    g->values = (char *)p->buffer[type] + (size_t)start * elem_size(type);
}

/* INST TYPE N VR... INDEX...: how every set and record group starts; returns TYPE */
static int group_head(Plan *p, CosimTransfer *g) {
    const int64_t i = plan_integer(&p->in);
    const int type = plan_type(&p->in);
    g->instance = (int32_t)i;
    g->n = plan_integer(&p->in);
    g->vr = vr_list(p, g->n);
    g->index = int_list(p, g->n);
    g->kind = type == 0 ? COSIM_REAL : COSIM_INT;
    g->component = p->inst[i].c;
    return type;
}

/* set INST TYPE N VR... GATHER... : inputs gathered from the value buffer */
static void set_group(Plan *p, CosimTransfer *g) {
    const int type = group_head(p, g);
    g->fn = p->inst[g->instance].set[type];
    g->values = plan_alloc(&p->in, g->n, elem_size(type));
    g->source = p->buffer[type];
}

/* sample INST TYPE N VR... COLUMNS... : into its own scratch array, then into the columns (every
 * value a double in the row: cosim_loop.h's byte offsets and field kind) */
static void sample_group(Plan *p, CosimTransfer *g) {
    const int type = group_head(p, g);
    int64_t *offsets = (int64_t *)g->index;
    for (int64_t j = 0; j < g->n; j++) offsets[j] *= (int64_t)sizeof(double);
    g->offset = COSIM_REAL;
    g->fn = p->inst[g->instance].get[type];
    g->values = plan_alloc(&p->in, g->n, elem_size(type));
}

/* sampler INTERVAL LAST_TICK COLUMNS GROUPS, then its groups; its chunk holds every row of the run */
static void read_sampler(Plan *p, CosimSampler *S) {
    CosimTransfer *groups;
    int64_t columns;
    plan_expect(&p->in, "sampler");
    S->interval_ticks = plan_integer(&p->in);
    S->last_tick = plan_integer(&p->in);
    columns = plan_integer(&p->in);
    S->row_bytes = columns * (int64_t)sizeof(double);
    S->n_groups = plan_integer(&p->in);
    if (S->interval_ticks < 1) plan_die(&p->in, "sampler interval %lld is not positive", (long long)S->interval_ticks);
    S->capacity = S->last_tick / S->interval_ticks + 1;
    S->rows = plan_alloc(&p->in, S->capacity * columns, sizeof(double));
    groups = plan_alloc(&p->in, S->n_groups, sizeof *groups);
    for (int64_t k = 0; k < S->n_groups; k++) plan_expect(&p->in, "sample"), sample_group(p, &groups[k]);
    S->groups = groups;
}

static void read_instances(Plan *p) {
    p->inst = plan_section(&p->in, "instances", &p->n_inst, sizeof *p->inst);
    p->step_ticks = plan_alloc(&p->in, p->n_inst, sizeof *p->step_ticks);
    p->components = plan_alloc(&p->in, p->n_inst, sizeof *p->components);
    p->do_step = plan_alloc(&p->in, p->n_inst, sizeof *p->do_step);
    for (int64_t k = 0; k < p->n_inst; k++) {
        Instance *in = &p->inst[k];
        plan_expect(&p->in, "instance");
        plan_token(&p->in, in->name);
        p->step_ticks[k] = plan_integer(&p->in);
        plan_hex_string(&p->in, in->library);
        plan_token(&p->in, in->guid);
        plan_hex_string(&p->in, in->resources);
        instantiate(p, in);
        p->components[k] = in->c;
        p->do_step[k] = (cosim_do_step_fn)symbol(p, in, "fmi2DoStep");
    }
}

static void read_transfers(Plan *p) {
    plan_expect(&p->in, "buffers");
    for (int k = 0; k < 3; k++) {
        p->buffer_size[k] = plan_integer(&p->in);
        p->buffer[k] = plan_alloc(&p->in, p->buffer_size[k], elem_size(k));
    }
    p->gets = plan_section(&p->in, "gets", &p->n_get, sizeof *p->gets);
    for (int64_t k = 0; k < p->n_get; k++) plan_expect(&p->in, "get"), get_group(p, &p->gets[k]);
    p->sets = plan_section(&p->in, "sets", &p->n_set, sizeof *p->sets);
    for (int64_t k = 0; k < p->n_set; k++) plan_expect(&p->in, "set"), set_group(p, &p->sets[k]);
    p->samplers = plan_section(&p->in, "samplers", &p->n_samplers, sizeof *p->samplers);
    for (int64_t k = 0; k < p->n_samplers; k++) read_sampler(p, &p->samplers[k]);
    /* groups are written instance by instance: the CSR starts per instance */
    p->get_start = plan_alloc(&p->in, p->n_inst + 1, sizeof(int64_t));
    p->set_start = plan_alloc(&p->in, p->n_inst + 1, sizeof(int64_t));
    for (int64_t i = 0, g = 0, s = 0; i < p->n_inst; i++) {
        while (g < p->n_get && p->gets[g].instance == i) g++;
        while (s < p->n_set && p->sets[s].instance == i) s++;
        p->get_start[i + 1] = g;
        p->set_start[i + 1] = s;
    }
    if (p->get_start[p->n_inst] != p->n_get || p->set_start[p->n_inst] != p->n_set)
        plan_die(&p->in, "get/set groups are not in instance order");
}

static void read_plan(Plan *p) {
    char t[PLAN_MAX_TOKEN];
    plan_expect(&p->in, "cosim-floor-plan");
    plan_expect(&p->in, "1");
    p->dt = plan_real_field(&p->in, "dt");
    p->stop_ticks = plan_integer_field(&p->in, "stop_ticks");
    p->stop_time = plan_real_field(&p->in, "stop_time");
    p->init_passes = plan_integer_field(&p->in, "init_passes");
    read_instances(p);
    for (;;) { /* parameters in the order the master applies them */
        plan_token(&p->in, t);
        if (!strcmp(t, "param")) parameter(p);
        else if (!strcmp(t, "string")) string_parameter(p);
        else if (!strcmp(t, "end_parameters")) break;
        else plan_die(&p->in, "unexpected '%s' among the parameters", t);
    }
    read_transfers(p);
    p->period = plan_integer_field(&p->in, "period");
    plan_expect(&p->in, "offsets"), p->n_offsets = plan_integer(&p->in), p->offsets = int_list(p, p->n_offsets);
    plan_expect(&p->in, "op_start"), p->op_start = int_list(p, plan_integer(&p->in));
    p->n_ops = plan_integer_field(&p->in, "ops");
    p->ops = plan_alloc(&p->in, 2 * p->n_ops, sizeof *p->ops);
    for (int64_t k = 0; k < 2 * p->n_ops; k++) p->ops[k] = (int32_t)plan_integer(&p->in);
    plan_expect(&p->in, "end");
}

/* ------------------------------------------------------------------------------------- running */

static double now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static void check(const Plan *p, int status, const char *what, int64_t i) {
    if (status > fmi2Warning) plan_die(&p->in, "%s of %s returned status %d", what, p->inst[i].name, status);
}

static void get_all(const Plan *p, int64_t i) {
    for (int64_t g = p->get_start[i]; g < p->get_start[i + 1]; g++) {
        const CosimTransfer *x = &p->gets[g];
        check(p,
              x->kind == COSIM_REAL ? ((cosim_real_fn)x->fn)(x->component, x->vr, (size_t)x->n, x->values)
                                    : ((cosim_int_fn)x->fn)(x->component, x->vr, (size_t)x->n, x->values),
              "fmi2Get (initialization)", i);
    }
}

static void set_all(const Plan *p, int64_t i) {
    for (int64_t g = p->set_start[i]; g < p->set_start[i + 1]; g++) {
        const CosimTransfer *x = &p->sets[g];
        const size_t e = x->kind == COSIM_REAL ? sizeof(double) : sizeof(int);
        for (int64_t j = 0; j < x->n; j++)
            memcpy((char *)x->values + j * e, (const char *)x->source + x->index[j] * e, e);
        check(p,
              x->kind == COSIM_REAL ? ((cosim_real_fn)x->fn)(x->component, x->vr, (size_t)x->n, x->values)
                                    : ((cosim_int_fn)x->fn)(x->component, x->vr, (size_t)x->n, x->values),
              "fmi2Set (initialization)", i);
    }
}

/* The master's _initialize: outputs to inputs in order until the value buffers stop changing. */
static void initialize(Plan *p) {
    void *snap[3];
    for (int k = 0; k < 3; k++) snap[k] = plan_alloc(&p->in, p->buffer_size[k], elem_size(k));
    for (int64_t i = 0; i < p->n_inst; i++) {
        check(p, p->inst[i].setup(p->inst[i].c, fmi2False, 0.0, 0.0, fmi2True, p->stop_time), "fmi2SetupExperiment", i);
        check(p, p->inst[i].enter(p->inst[i].c), "fmi2EnterInitializationMode", i);
    }
    for (int64_t i = 0; i < p->n_inst; i++) get_all(p, i);
    for (int64_t pass = 0; pass < p->init_passes; pass++) {
        int same = 1;
        for (int k = 0; k < 3; k++) memcpy(snap[k], p->buffer[k], (size_t)p->buffer_size[k] * elem_size(k));
        for (int64_t i = 0; i < p->n_inst; i++) set_all(p, i), get_all(p, i);
        for (int k = 0; k < 3; k++) same &= !memcmp(snap[k], p->buffer[k], (size_t)p->buffer_size[k] * elem_size(k));
        if (same) break;
    }
    for (int64_t i = 0; i < p->n_inst; i++)
        check(p, p->inst[i].exit_init(p->inst[i].c), "fmi2ExitInitializationMode", i);
    for (int64_t i = 0; i < p->n_inst; i++) get_all(p, i);
    for (int k = 0; k < 3; k++) free(snap[k]);
}

static CosimLoop loop_of(Plan *p) {
    CosimLoop L;
    memset(&L, 0, sizeof L);
    L.dt = p->dt, L.stop_ticks = p->stop_ticks, L.period = p->period, L.n_offsets = p->n_offsets;
    L.offsets = p->offsets, L.op_start = p->op_start, L.ops = p->ops;
    L.n_instances = p->n_inst, L.components = p->components, L.do_step = p->do_step, L.step_ticks = p->step_ticks;
    L.gets = p->gets, L.sets = p->sets, L.get_start = p->get_start, L.set_start = p->set_start;
    L.samplers = p->samplers, L.n_samplers = p->n_samplers;
    return L;
}

static void free_transfers(CosimTransfer *t, int64_t n, int owns_values) {
    for (int64_t k = 0; k < n; k++) {
        free((void *)t[k].vr);
        free((void *)t[k].index);
        if (owns_values) free(t[k].values);
    }
    free(t);
}

/* Free the instances and everything read from the plan (so a leak checker sees none). */
static void free_plan(Plan *p) {
    for (int64_t i = 0; i < p->n_inst; i++) {
        p->inst[i].terminate(p->inst[i].c);
        p->inst[i].free_instance(p->inst[i].c);
        dlclose(p->inst[i].dll);
    }
    free_transfers(p->gets, p->n_get, 0);
    free_transfers(p->sets, p->n_set, 1);
    for (int64_t k = 0; k < p->n_samplers; k++) {
        free_transfers((CosimTransfer *)p->samplers[k].groups, p->samplers[k].n_groups, 1);
        free(p->samplers[k].rows);
    }
    free(p->samplers);
    for (int k = 0; k < 3; k++) free(p->buffer[k]);
    free(p->offsets), free(p->op_start), free(p->ops), free(p->step_ticks), free(p->get_start), free(p->set_start);
    free(p->inst), free(p->components), free(p->do_step);
}

/* Every sampler's rows, sampler after sampler; returns the rows written. */
static int64_t write_samples(const Plan *p, const char *path) {
    int64_t rows = 0;
    FILE *out = fopen(path, "wb");
    if (!out) plan_die(&p->in, "cannot write %s", path);
    for (int64_t k = 0; k < p->n_samplers; k++) {
        const CosimSampler *S = &p->samplers[k];
        const size_t n = (size_t)(S->filled * S->row_bytes) / sizeof(double);
        if (fwrite(S->rows, sizeof(double), n, out) != n) plan_die(&p->in, "cannot write %s", path);
        rows += S->filled;
    }
    fclose(out);
    return rows;
}

int main(int argc, char **argv) {
    Plan p;
    CosimLoop L;
    CosimState st;
    double t0, t1, t2;
    int64_t cycles, rows;
    memset(&p, 0, sizeof p);
    plan_open(&p.in, argc, argv, "bare_c_master");
    t0 = now();
    read_plan(&p);
    fclose(p.in.f);
    initialize(&p);
    L = loop_of(&p);
    memset(&st, 0, sizeof st);
    cycles = (p.stop_ticks + p.period - 1) / p.period;
    t1 = now();
    cosim_run_periods(&L, 0, cycles, 0.0, &st);
    t2 = now();
    rows = write_samples(&p, argv[2]);
    printf("{\"loop_wall_s\": %.9g, \"setup_wall_s\": %.9g, \"rows\": %lld, \"status\": %d, "
           "\"instance\": %d, \"tick\": %lld, \"ticks\": %lld}\n",
           t2 - t1, t1 - t0, (long long)rows, st.status, st.instance, (long long)st.tick, (long long)p.stop_ticks);
    free_plan(&p);
    return st.status > fmi2Warning ? 1 : 0;
}

/* The monolithic reference: the system's model code in one program, no FMI, no coupling step.
 *
 *     mrobot_monolithic PLAN RECORD_OUT      (PLAN written by analysis/monolithic/reference.py)
 *
 * Every part (supervisor, drives, arm, ...) is the model's own C code (model.c and its helpers,
 * linked in through model_part.c), and every part takes a step of the same size h (by default the
 * drive's current-loop period, the fastest rate in the system), unless the plan keeps a part at
 * its own, slower rate (a sampled-data controller such as a 1 kHz trajectory generator): such a
 * part steps every `every` steps. Parts the master would read late (slower than a target, or
 * without inputs) publish their outputs when time reaches them, as in the co-simulation. Within a step the parts go in the
 * dependency order of the system file and each reads its inputs directly from the value arrays of
 * the parts it is connected to, as they are at that moment: a part after its source sees the value
 * the source produced for the end of the step, a part before it the value at the step's start.
 * With h equal to the drive's current tick, that is exactly how the drive's own sampled loops see
 * the plant, so no coupling step or hold other than the physical one remains.
 *
 * Recorded rows go to RECORD_OUT as raw doubles (rows x columns); one JSON line on stdout gives
 * the wall time and the status (a failing part is named on stderr and the rows so far are kept).
 */
#define _POSIX_C_SOURCE 200809L
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "monolithic.h"
#include "plan_reader.h"

/* every model linked in: X(Model) for each, from the build (parts.inc) */
#define X(M) extern const MonoModel M##_mono;
#include "parts.inc"
#undef X
#define X(M) &M##_mono,
static const MonoModel *const MODELS[] = {
#include "parts.inc"
    NULL};
#undef X

typedef struct {
    const MonoModel *model;
    void *m;
    char name[256];
    int64_t in_start, in_end; /* this part's inputs: conn[in_start .. in_end) */
    int64_t every;            /* steps of h per step of this part: 1, or a kept slower rate */
    int64_t late;             /* publishes its outputs when time reaches them (see below) */
    /* A late publisher (the master's rule, cosim/model/schedule.py late_publishers: a part slower than
     * one of its targets, or one without inputs) is read by its targets from these copies, taken
     * at its communication points before it steps (the master's GET before STEP). */
    double *pub_r;
    int *pub_i, *pub_b;
} Part;

typedef struct {
    int type;
    int64_t src, dst;
    unsigned src_vr, dst_vr;
} Connection;

typedef struct {
    PlanReader in; /* the plan file being read */
    double h;
    int64_t steps, record_every, n_parts, n_conn, n_rec, init_passes, rows;
    Part *parts;
    Connection *conn;
    int *rec_type;
    int64_t *rec_part;
    unsigned *rec_vr;
    double *record;
} Plan;

static int64_t part_index(Plan *p) {
    const int64_t k = plan_integer(&p->in);
    if (k < 0 || k >= p->n_parts) plan_die(&p->in, "part %lld does not exist", (long long)k);
    return k;
}

static void check_vr(const Plan *p, const Part *part, int type, unsigned vr) {
    const size_t n[] = {part->model->n_real, part->model->n_integer, part->model->n_boolean};
    if (vr >= n[type]) plan_die(&p->in, "%s: value reference %u out of range for type %d", part->name, vr, type);
}

static void *values(const Part *part, int type) {
    if (type == PLAN_REAL) return part->model->reals(part->m);
    return type == PLAN_INTEGER ? (void *)part->model->integers(part->m) : (void *)part->model->booleans(part->m);
}

/* What a target reads: the live values, or the published copy of a part kept at a slower rate. */
static const void *outputs(const Part *part, int type) {
    if (!part->late) return values(part, type);
    return type == PLAN_REAL      ? (const void *)part->pub_r
           : type == PLAN_INTEGER ? (const void *)part->pub_i
                                  : (const void *)part->pub_b;
}

static void publish(const Part *part) {
    memcpy(part->pub_r, part->model->reals(part->m), part->model->n_real * sizeof(double));
    memcpy(part->pub_i, part->model->integers(part->m), part->model->n_integer * sizeof(int));
    memcpy(part->pub_b, part->model->booleans(part->m), part->model->n_boolean * sizeof(int));
}

static void read_parts(Plan *p) {
    char model[PLAN_MAX_TOKEN];
    p->parts = plan_section(&p->in, "parts", &p->n_parts, sizeof *p->parts);
    for (int64_t k = 0; k < p->n_parts; k++) {
        Part *part = &p->parts[k];
        plan_expect(&p->in, "part");
        plan_token(&p->in, model);
        plan_token(&p->in, part->name);
        part->every = plan_integer(&p->in);
        part->late = plan_integer(&p->in);
        if (part->every < 1) plan_die(&p->in, "%s: a step of %lld h", part->name, (long long)part->every);
        for (const MonoModel *const *m = MODELS; *m && !part->model; m++)
            if (!strcmp((*m)->name, model)) part->model = *m;
        if (!part->model) plan_die(&p->in, "model %s is not linked into this program", model);
        if (!(part->m = part->model->create(part->name))) plan_die(&p->in, "out of memory");
        part->pub_r = plan_alloc(&p->in, (int64_t)part->model->n_real, sizeof(double));
        part->pub_i = plan_alloc(&p->in, (int64_t)part->model->n_integer, sizeof(int));
        part->pub_b = plan_alloc(&p->in, (int64_t)part->model->n_boolean, sizeof(int));
    }
}

static void read_values(Plan *p) {
    char t[PLAN_MAX_TOKEN], s[PLAN_MAX_TOKEN];
    plan_expect(&p->in, "values");
    for (;;) {
        Part *part;
        unsigned vr;
        plan_token(&p->in, t);
        if (!strcmp(t, "end_values")) return;
        part = &p->parts[part_index(p)];
        vr = (unsigned)plan_integer(&p->in);
        if (!strcmp(t, "Real")) {
            check_vr(p, part, PLAN_REAL, vr);
            part->model->reals(part->m)[vr] = plan_real(&p->in);
        } else if (!strcmp(t, "Integer") || !strcmp(t, "Boolean")) {
            const int type = t[0] == 'I' ? PLAN_INTEGER : PLAN_BOOLEAN;
            check_vr(p, part, type, vr);
            ((int *)values(part, type))[vr] = (int)plan_integer(&p->in);
        } else if (!strcmp(t, "String")) {
            plan_hex_string(&p->in, s);
            if (part->model->set_string(part->m, vr, s))
                plan_die(&p->in, "%s: string %u cannot be set", part->name, vr);
        } else {
            plan_die(&p->in, "unexpected '%s' among the values", t);
        }
    }
}

/* connections arrive sorted by destination part: each part's inputs are one slice */
static void read_connections(Plan *p) {
    p->conn = plan_section(&p->in, "connections", &p->n_conn, sizeof *p->conn);
    for (int64_t k = 0; k < p->n_conn; k++) {
        Connection *c = &p->conn[k];
        plan_expect(&p->in, "conn");
        c->type = plan_type(&p->in);
        c->src = part_index(p), c->src_vr = (unsigned)plan_integer(&p->in);
        c->dst = part_index(p), c->dst_vr = (unsigned)plan_integer(&p->in);
        check_vr(p, &p->parts[c->src], c->type, c->src_vr);
        check_vr(p, &p->parts[c->dst], c->type, c->dst_vr);
        if (k > 0 && c->dst < p->conn[k - 1].dst) plan_die(&p->in, "connections are not sorted by destination");
    }
    for (int64_t k = 0, c = 0; k < p->n_parts; k++) {
        p->parts[k].in_start = c;
        while (c < p->n_conn && p->conn[c].dst == k) c++;
        p->parts[k].in_end = c;
    }
}

static void read_plan(Plan *p) {
    plan_expect(&p->in, "mono-plan");
    plan_expect(&p->in, "1");
    p->h = plan_real_field(&p->in, "h");
    p->steps = plan_integer_field(&p->in, "steps");
    p->record_every = plan_integer_field(&p->in, "record_every");
    p->init_passes = plan_integer_field(&p->in, "init_passes");
    read_parts(p);
    read_values(p);
    read_connections(p);
    p->rec_type = plan_section(&p->in, "records", &p->n_rec, sizeof(int));
    p->rec_part = plan_alloc(&p->in, p->n_rec, sizeof(int64_t));
    p->rec_vr = plan_alloc(&p->in, p->n_rec, sizeof(unsigned));
    for (int64_t k = 0; k < p->n_rec; k++) {
        plan_expect(&p->in, "rec");
        p->rec_type[k] = plan_type(&p->in);
        p->rec_part[k] = part_index(p);
        p->rec_vr[k] = (unsigned)plan_integer(&p->in);
        check_vr(p, &p->parts[p->rec_part[k]], p->rec_type[k], p->rec_vr[k]);
    }
    plan_expect(&p->in, "end");
}

/* ------------------------------------------------------------------------------------- running */

static void take_inputs(const Plan *p, const Part *part) {
    for (int64_t k = part->in_start; k < part->in_end; k++) {
        const Connection *c = &p->conn[k];
        const Part *src = &p->parts[c->src];
        if (c->type == PLAN_REAL)
            part->model->reals(part->m)[c->dst_vr] = ((const double *)outputs(src, PLAN_REAL))[c->src_vr];
        else ((int *)values(part, c->type))[c->dst_vr] = ((const int *)outputs(src, c->type))[c->src_vr];
    }
}

static int sources_equal(const Plan *p, const double *snap) {
    for (int64_t k = 0; k < p->n_conn; k++) {
        const Connection *c = &p->conn[k];
        const Part *src = &p->parts[c->src];
        const double v = c->type == PLAN_REAL ? src->model->reals(src->m)[c->src_vr]
                                              : (double)((const int *)values(src, c->type))[c->src_vr];
        if (v != snap[k]) return 0;
    }
    return 1;
}

static void snapshot(const Plan *p, double *snap) {
    for (int64_t k = 0; k < p->n_conn; k++) {
        const Connection *c = &p->conn[k];
        const Part *src = &p->parts[c->src];
        snap[k] = c->type == PLAN_REAL ? src->model->reals(src->m)[c->src_vr]
                                       : (double)((const int *)values(src, c->type))[c->src_vr];
    }
}

static void record_row(Plan *p) {
    double *row = p->record + p->rows * p->n_rec;
    for (int64_t k = 0; k < p->n_rec; k++) {
        const Part *part = &p->parts[p->rec_part[k]];
        row[k] = p->rec_type[k] == PLAN_REAL ? part->model->reals(part->m)[p->rec_vr[k]]
                                             : (double)((const int *)values(part, p->rec_type[k]))[p->rec_vr[k]];
    }
    p->rows++;
}

/* Parameters, then initial outputs passed on to inputs until they no longer change (what the
 * co-simulation master does in initialization mode). Returns the failing part or -1. */
static int64_t initialize(const Plan *p, int *status) {
    double *snap = plan_alloc(&p->in, p->n_conn, sizeof(double));
    for (int64_t k = 0; k < p->n_parts; k++) {
        const Part *part = &p->parts[k];
        if ((*status = part->model->apply_parameters(part->m)) > 1) return free(snap), k;
        if ((*status = part->model->initialize(part->m)) > 1) return free(snap), k;
    }
    for (int64_t k = 0; k < p->n_parts; k++) publish(&p->parts[k]);
    for (int64_t pass = 0; pass < p->init_passes; pass++) {
        snapshot(p, snap);
        for (int64_t k = 0; k < p->n_parts; k++) {
            const Part *part = &p->parts[k];
            take_inputs(p, part);
            if ((*status = part->model->initialize(part->m)) > 1) return free(snap), k;
        }
        for (int64_t k = 0; k < p->n_parts; k++) publish(&p->parts[k]);
        if (sources_equal(p, snap)) break;
    }
    for (int64_t k = 0; k < p->n_parts; k++) publish(&p->parts[k]);
    free(snap);
    return -1;
}

static double now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* The steps; returns the failing part or -1, with its status and step. */
static int64_t run(Plan *p, int *status, int64_t *failed_step) {
    for (int64_t s = 0; s < p->steps; s++) {
        const double t = (double)s * p->h;
        for (int64_t k = 0; k < p->n_parts; k++) {
            const Part *part = &p->parts[k];
            if (s % part->every) continue;
            if (part->late) publish(part); /* its outputs at t, before it steps past t */
            take_inputs(p, part);
            if ((*status = part->model->step(part->m, t, (double)part->every * p->h)) > 1) {
                *failed_step = s;
                return k;
            }
        }
        if ((s + 1) % p->record_every == 0) record_row(p);
    }
    return -1;
}

int main(int argc, char **argv) {
    Plan p;
    FILE *out;
    int status = 0;
    int64_t failed = -1, failed_step = -1;
    double t0, t1;
    memset(&p, 0, sizeof p);
    plan_open(&p.in, argc, argv, "mrobot_monolithic");
    read_plan(&p);
    fclose(p.in.f);
    if (p.h <= 0.0 || p.steps < 0 || p.record_every < 1) plan_die(&p.in, "h, steps or record_every out of range");
    p.record = plan_alloc(&p.in, (p.steps / p.record_every + 1) * p.n_rec, sizeof(double));
    t0 = now();
    failed = initialize(&p, &status);
    if (failed < 0) {
        record_row(&p);
        failed = run(&p, &status, &failed_step);
    }
    t1 = now();
    if (failed >= 0)
        fprintf(stderr, "mrobot_monolithic: part %s failed with status %d at t = %.9g s\n", p.parts[failed].name,
                status, failed_step < 0 ? 0.0 : (double)failed_step * p.h);
    if (!(out = fopen(argv[2], "wb")) ||
        fwrite(p.record, sizeof(double), (size_t)(p.rows * p.n_rec), out) != (size_t)(p.rows * p.n_rec))
        plan_die(&p.in, "cannot write %s", argv[2]);
    fclose(out);
    printf("{\"wall_s\": %.9g, \"rows\": %lld, \"columns\": %lld, \"status\": %d, \"failed_part\": %lld, "
           "\"failed_step\": %lld}\n",
           t1 - t0, (long long)p.rows, (long long)p.n_rec, status, (long long)failed, (long long)failed_step);
    for (int64_t k = 0; k < p.n_parts; k++) {
        p.parts[k].model->destroy(p.parts[k].m);
        free(p.parts[k].pub_r), free(p.parts[k].pub_i), free(p.parts[k].pub_b);
    }
    free(p.parts), free(p.conn), free(p.rec_type), free(p.rec_part), free(p.rec_vr), free(p.record);
    return failed >= 0 ? 1 : 0;
}

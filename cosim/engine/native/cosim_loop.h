/* The master's inner loop in C: walks the flat op table of cosim/model/schedule.py and calls the FMUs'
 * own fmi2DoStep / fmi2Get* / fmi2Set* (or fmi3DoStep / fmi3Get* / fmi3Set*) through function
 * pointers, and samples for the observers.
 *
 * Who fills it in: the Python master (cosim/engine/native_loop.py) from the very arrays its Python
 * loop uses (the same value buffers, value-reference arrays and sample chunk buffers, by address),
 * and the bare C master (analysis/benchmarks/bare_c_master.c) from a plan file the Python side
 * writes. Nothing here allocates, owns or frees memory: every pointer belongs to the caller and
 * must outlive the run.
 *
 * Semantics (identical to PythonLoop.run_periods of cosim/engine/python_loop.py, so results are bit-identical): tick k, time t = (double)k * dt; first every sample due at or before
 * k (each sampler's next_tick, then every interval_ticks up to last_tick), one get per group into
 * the next row of the sampler's chunk buffer; then the ops at offset k % period, in table order:
 *     GET i    one fmi2Get<type> (fmi3Get<type>) per group of instance i into the master's value buffer (with a
 *              history, the Real values shifted into it first when they are for a later time)
 *     SET i    gather each group's inputs from the value buffer, one fmi2Set<type> per group;
 *              with extrapolation, the Real inputs from the value history and the weights of
 *              cosim/model/extrapolation.py (same formula, same order of operations), and the
 *              coupling defect of each Real input accumulated when asked for; then the inputs
 *              whose units convert given scale * x + shift; and then the inputs from files at
 *              tick k (CosimInputTable)
 *     STEP i   fmi2DoStep(t, step_ticks[i] * dt, fmi2True) (fmi3DoStep alike)
 *   At the stop, the samples due up to stop_ticks. The first status > fmi2Warning stops the run
 *   and is reported with the op, instance and tick.
 */
#ifndef COSIM_LOOP_H
#define COSIM_LOOP_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

/* opcodes of cosim/model/schedule.py */
enum { COSIM_GET = 1, COSIM_SET = 2, COSIM_STEP = 3 };
/* where a run failed when it was not an op of the table: taking a sample; a SET's inputs from a file */
enum { COSIM_SAMPLE = 4, COSIM_SET_FROM_FILE = 5 };
/* CosimState.running_op while the pool steps an offset's independent tasks */
#define COSIM_RUNNING_POOL (-1000000)
/* CosimState.running_op while groups of instances run on the pool (cosim_run_periods with groups) */
#define COSIM_RUNNING_GROUPS (-1000001)
/* Kinds of values, as the master holds them (a transfer's kind) and as an FMU takes them (its
 * element_kind): Real (double), Integer (int32_t: fmi2Integer, FMI 3.0's Int32), Boolean (int32_t,
 * as fmi2Boolean is), FMI 3.0's other numbers in their own C types (an Enumeration as int64_t),
 * and FMI 3.0's one-byte bool (an FMI 3.0 Boolean's elements, a recorded Boolean). A String's or
 * Binary's group is moved by Python: fn is then a cosim_callback_fn. Every conversion between
 * kinds made here is exact (the master converts only without loss: cosim/fmi/description.py). */
enum {
    COSIM_REAL = 0,
    COSIM_INT = 1,
    COSIM_BOOL = 2,
    COSIM_FLOAT32 = 3,
    COSIM_INT8 = 4,
    COSIM_UINT8 = 5,
    COSIM_INT16 = 6,
    COSIM_UINT16 = 7,
    COSIM_UINT32 = 8,
    COSIM_INT64 = 9,
    COSIM_UINT64 = 10,
    COSIM_BOOL8 = 11,
    COSIM_CALLBACK = 12
};
/* Calling conventions of an instance's functions (zero, the default, is FMI 2.0). */
enum { COSIM_FMI2 = 0, COSIM_FMI3 = 1 };

typedef int (*cosim_do_step_fn)(void *c, double t, double h, int no_set_state_prior);
typedef int (*cosim_real_fn)(void *c, const unsigned *vr, size_t n, double *value);
typedef int (*cosim_int_fn)(void *c, const unsigned *vr, size_t n, int *value);
/* fmi3DoStep: its four outputs are read by no one here (these Co-Simulation FMUs have no events
 * and never end a run early; the Python loop ignores them alike) */
typedef int (*cosim_do_step3_fn)(void *instance, double t, double h, bool no_set_state_prior,
                                 bool *event_handling_needed, bool *terminate, bool *early_return,
                                 double *last_successful_time);
typedef int (*cosim_float64_fn)(void *instance, const unsigned *vr, size_t n_vr, double *values, size_t n_values);
typedef int (*cosim_float32_fn)(void *instance, const unsigned *vr, size_t n_vr, float *values, size_t n_values);
typedef int (*cosim_int8_fn)(void *instance, const unsigned *vr, size_t n_vr, int8_t *values, size_t n_values);
typedef int (*cosim_uint8_fn)(void *instance, const unsigned *vr, size_t n_vr, uint8_t *values, size_t n_values);
typedef int (*cosim_int16_fn)(void *instance, const unsigned *vr, size_t n_vr, int16_t *values, size_t n_values);
typedef int (*cosim_uint16_fn)(void *instance, const unsigned *vr, size_t n_vr, uint16_t *values, size_t n_values);
typedef int (*cosim_int32_fn)(void *instance, const unsigned *vr, size_t n_vr, int32_t *values, size_t n_values);
typedef int (*cosim_uint32_fn)(void *instance, const unsigned *vr, size_t n_vr, uint32_t *values, size_t n_values);
typedef int (*cosim_int64_fn)(void *instance, const unsigned *vr, size_t n_vr, int64_t *values, size_t n_values);
typedef int (*cosim_uint64_fn)(void *instance, const unsigned *vr, size_t n_vr, uint64_t *values, size_t n_values);
typedef int (*cosim_bool_fn)(void *instance, const unsigned *vr, size_t n_vr, bool *values, size_t n_values);
/* A group moved by Python (String, Binary): the whole get, gather and set, or sample into row
 * `row` of its sampler's chunk (-1 for a get or set); returns the FMI status. */
typedef int (*cosim_callback_fn)(int64_t row);

/* One Get/Set call of one instance for one value type, over n scalars.
 *
 * FMI 2.0: fn(component, vr, n, values). FMI 3.0: an array variable has one value reference, so
 * the call is on whole variables: fn(component, vr, n_vr, elements, n_elements) with elements[]
 * holding every element of the n_vr variables and pick[j] the element of scalar j. A get picks
 * the scalars out of elements into values; a set puts them in and hands every element, the ones
 * not named being what was set before (the caller keeps elements between calls). A get whose
 * outputs are of a narrower type than the buffer's (converted: Float32 into Real, ...) has
 * elements in either convention: the FMU's values of element_kind, cast into values. */
typedef struct {
    void *fn; /* fmi2GetReal .. fmi2SetBoolean, fmi3GetFloat64 .. fmi3SetBoolean, or a cosim_callback_fn */
    void *component;
    const unsigned *vr; /* FMI 2.0: n scalar value references; FMI 3.0: n_vr variables' */
    int64_t n;
    int32_t kind;         /* COSIM_REAL .. COSIM_UINT64 (the values'), or COSIM_CALLBACK */
    int32_t instance;     /* index in the op table, for error reports */
    void *values;         /* GET: where the values go; SET: the array handed to fmi2Set; sample: scratch */
    const void *source;   /* SET: the master's value buffer of this type; otherwise unused */
    const int64_t *index; /* SET: gather index into source; sample: the byte offset of each value in a row */
    int64_t offset;       /* GET: position of the first value in the buffer; SET: the run's index
                             of its first input (defect statistics); sample: the kind of its fields
                             in a row (COSIM_BOOL8 for a Boolean, or as the values) */
    int32_t convention;   /* COSIM_FMI2 or COSIM_FMI3; the fields below are FMI 3.0's, or a converting get's */
    int32_t element_kind; /* the kind of elements[] */
    int64_t n_vr;         /* variables named by vr */
    int64_t n_elements;   /* their elements */
    void *elements;       /* [n_elements] of element_kind, kept by the caller between calls; NULL: none
                             (an FMI 3.0 get then takes its elements into values: n_elements == n,
                             scalar j element j, element_kind == kind) */
    const int64_t *pick;  /* [n]: the element of each scalar; NULL: scalar j is element j, n_elements == n */
    /* SET of Real or Float32 values: the n_convert inputs whose units convert (cosim/model/units.py),
     * values[convert_at[k]] = values[convert_at[k]] * scale[k] + shift[k] before the call; 0: none */
    int64_t n_convert;
    const int64_t *convert_at;
    const double *scale, *shift;
} CosimTransfer;

/* Extrapolation and the coupling defect (cosim/model/extrapolation.py: what the tables mean). The
 * history holds slots 1 .. depth-1 of every Real source value (slot 0 is the value buffer). */
typedef struct {
    int32_t order;                /* 0 zero-order hold, 1 linear, 2 quadratic */
    int32_t defects;              /* accumulate the coupling defect */
    int64_t depth, n_real;        /* history slots (with slot 0), Real values in the buffer */
    double *history;              /* (depth - 1) x n_real */
    int64_t *last_publication;    /* per instance: tick of its newest publication */
    const int64_t *publish_delay; /* per instance: ticks from a GET to its outputs' time */
    int64_t levels, slots;        /* weight tables: levels x slots x 2 */
    const int64_t *op_slot;       /* per op of the period: first slot of its inputs, or -1 */
    const double *weights, *defect_weights;
    const int32_t *defect_slots;
    double *defect_max, *defect_sum_sq; /* per Real input of the run */
    int64_t *defect_count;
    /* power bonds (cosim/engine/coupling.py): per bond A, B, buffer position of A's effort, input of A's
     * flow, input of B's effort, buffer position of B's flow; steps h_A, h_B; delivered,
     * received, B's previous flow, max |residual|; the residual's trace every trace_every ticks */
    int64_t n_bonds, trace_every;
    const int64_t *bond_index;
    const double *bond_step;
    double *bond_state, *trace;
    int64_t trace_len;
    /* the bonds of instance i: bond_list[bond_start[i] .. bond_start[i+1]), in index order */
    const int64_t *bond_start, *bond_list;
} CosimHistory;

/* The samples of one interval (for every observer of that interval), into a chunk buffer of typed
 * rows (a numpy structured array: each value at its byte offset) that the caller empties between calls. A call returns at a period boundary before the chunk could
 * overflow, so it must hold the samples of one period and those left before it:
 * 2 * (period / interval_ticks) + 2 rows, or all rows of the run. */
typedef struct {
    int64_t interval_ticks;
    int64_t next_tick; /* the next sample's tick; advanced by the loop */
    int64_t last_tick; /* the last sample's tick (at or before stop_ticks) */
    const CosimTransfer *groups;
    int64_t n_groups;
    unsigned char *rows; /* capacity rows of row_bytes, each value at its group's byte offset */
    int64_t capacity, row_bytes;
    int64_t filled; /* rows of the chunk taken; advanced by the loop, emptied by the caller */
} CosimSampler;

/* The inputs of one instance and type that one file drives (cosim/engine/file_inputs.py): at a SET
 * at tick k, the last row whose tick is at or before k; a held input its value, an interpolated one
 * y0 + (y1 - y0) * ((k - x0) / (x1 - x0)) with the next row; before the first row the first value,
 * from the last row on the last. Then set's Set call with the values in set.values (its kind). */
typedef struct {
    CosimTransfer set;          /* vr, n, kind, values: the inputs' Set call, as a SET group's */
    int64_t n_rows;             /* >= 1 */
    const double *ticks;        /* [n_rows]: each row's time in base ticks from the start, never decreasing */
    const double *table;        /* [n_rows x set.n], row by row */
    const int32_t *interpolate; /* [set.n]: 1 linear, 0 held */
} CosimInputTable;

/* Where a run stopped. */
typedef struct {
    int64_t tick;     /* next tick to run (== stop when done), or the failing tick */
    int32_t status;   /* 0 running/done; else the failing fmi2Status / fmi3Status */
    int32_t op;       /* the failing opcode, or COSIM_SAMPLE */
    int32_t instance; /* the failing instance (-1 for none) */
    int32_t group;    /* index of the failing call in gets / sets / the sampler's groups */
    int32_t sampler;  /* COSIM_SAMPLE: the failing sampler */
    int32_t ended;    /* 1: the failing STEP is an FMI 3.0 FMU ending the simulation (terminateSimulation),
                         reported as FMI 2.0 reports it, status fmi2Discard */
    double end_time;  /* ended: the FMU's lastSuccessfulTime */
    /* the call in progress, for a process that watches this state from outside (an isolated run,
       cosim/engine/isolated_run.py, reads it when the run's process dies): the op of the table
       being run, -2 - k while sampler k samples, COSIM_RUNNING_POOL while the pool runs offset
       running_group's tasks; the group of its call (a SET's file input tables follow every set:
       group (sets of all instances) + g) */
    int64_t running_op;
    int64_t running_group;
} CosimState;

/* A small persistent pool of native threads (cosim_pool.c) for stepping independent instances at
 * once: cosim_pool_run wakes every worker for one job and returns when each has done its share. */
typedef struct CosimPool CosimPool;
typedef void (*cosim_pool_job_fn)(void *job, int32_t worker);
enum { COSIM_MAX_WORKERS = 64 };
/* A pool of `workers` workers: the calling thread (worker 0) and workers - 1 threads; NULL when a
 * thread could not be started. */
CosimPool *cosim_pool_create(int32_t workers);
/* fn(job, w) on every worker w, 0 on the calling thread, the others on their threads; returns when
 * every call has returned (their writes then visible to the caller). */
void cosim_pool_run(CosimPool *pool, cosim_pool_job_fn fn, void *job);
/* The calling thread's id (Linux: gettid), async-signal-safe: a worker marks the group it runs with
 * it, and the crash handler, on the crashing thread, finds that group by it (crash_rows.c). */
int64_t cosim_thread_id(void);
void cosim_pool_free(CosimPool *pool);

/* Parallel stepping (cosim/model/schedule.py's independent_tasks): the ops at offset j that go in
 * parallel are the tasks task_start[j] .. task_start[j+1], task k the ops task_ops[task_op_start[k]
 * .. task_op_start[k+1]) (op indices, in table order: the instances of one task exchange values at
 * that tick; instances of different tasks do not), run by worker task_worker[k]. An offset with
 * parallel_offset[j] == 0 runs serially. A task that fails leaves its failure in task_state[k] (as
 * CosimState) and the failing op's index in failed_op[k] (-1: none, set before each tick): the run
 * reports the failure with the lowest op index, the one the serial loop would have met first, and
 * the master reads the others (the ops of other tasks ran to their end or their own failure). */
typedef struct {
    CosimPool *pool;
    const int64_t *task_start, *task_op_start, *task_ops;
    const int32_t *task_worker, *parallel_offset;
    CosimState *task_state;
    int64_t *failed_op;
} CosimParallel;

/* Groups of instances that share nothing (cosim/engine/native_loop.py's instance_groups: the
 * connected components of the connections and power bonds): on one wake-up of the pool they run
 * through every period of the call (up to the chunk's room, the periods asked for, the wall time),
 * each as if it were alone, a few periods at a time by whichever worker is free. Its own samples go
 * into its own fields of the rows, with its own copy of each sampler's cursor (every group's
 * cursors move alike: a row is complete when every group has passed it). Group g's ops at offset j
 * are ops[op_start[g * n_offsets + j] .. op_start[g * n_offsets + j + 1]) (op indices, table
 * order); its groups of sampler s samples[sample_start[g * n_samplers + s] .. +1). */
typedef struct {
    int64_t period;      /* the next period it runs */
    int64_t resume_tick; /* >= 0: it goes on at this tick of its period from op resume_op, its
                            samples there taken (after a discarded step taken again); -1: none */
    int64_t resume_op;
    int64_t *cursor;   /* [2 * n_samplers]: its own next_tick and filled of each sampler */
    int32_t done;      /* it reached the stop tick and took its samples up to it */
    int32_t failed;    /* it stopped at a failure: state, failed_at and failed_op say where */
    int64_t failed_at; /* the tick being run at the failure (a sample's row may be earlier) */
    int64_t failed_op; /* the failing op's index in the table, or -1: a sample */
    CosimState state;
    int32_t claimed; /* a worker runs it (its claim, atomic) */
    int64_t thread;  /* the thread id of the worker running it (cosim_thread_id), 0: none; a crash's
                        handler finds the group it was in by it (crash_rows.c) */
    int64_t pad[8];  /* no cache line shared with another group's fields */
} CosimGroupRun;

typedef struct {
    CosimPool *pool;
    int64_t n_groups;
    const int32_t *group_worker; /* the only worker that may run it (0: called through Python), or -1: any */
    const int64_t *op_start, *ops;
    const int64_t *sample_start, *samples;
    CosimGroupRun *runs;
    const int32_t *ended;   /* per instance: 1 once it ended the simulation (no more steps and sets); NULL: none */
    int64_t stop_tick;      /* the tick the groups end at: the run's stop, or where an FMU's end ends it */
    int32_t keep_positions; /* 0: every group starts the call at c0 with the samplers' cursors; 1: where it is */
} CosimGroups;

typedef struct {
    /* schedule */
    double dt; /* base tick [s] */
    int64_t stop_ticks, period, n_offsets;
    const int64_t *offsets, *op_start; /* CSR table over the offsets inside one period */
    const int32_t *ops;                /* (opcode, instance) pairs */
    /* instances */
    int64_t n_instances;
    void *const *components;
    const cosim_do_step_fn *do_step; /* fmi2DoStep, or fmi3DoStep cast to this type */
    const int32_t *convention;       /* per instance COSIM_FMI2 / COSIM_FMI3; NULL: all FMI 2.0 */
    const int64_t *step_ticks;
    /* transfers: GET / SET groups of instance i are gets[get_start[i] .. get_start[i+1]) etc. */
    const CosimTransfer *gets, *sets;
    const int64_t *get_start, *set_start;
    /* sampling for the observers */
    CosimSampler *samplers;
    int64_t n_samplers;
    /* NULL: zero-order hold, no defect estimate (the plain gather) */
    CosimHistory *history;
    double start_time; /* s: tick k is at start_time + k * dt */
    /* inputs from files, set at a SET of instance i after its connected ones:
     * input_tables[input_start[i] .. input_start[i+1]); NULL: none */
    const CosimInputTable *input_tables;
    const int64_t *input_start;
    /* NULL: every tick serially */
    const CosimParallel *parallel;
    /* NULL: no groups; else they run (and parallel is not used) */
    const CosimGroups *groups;
} CosimLoop;

/* Run the periods [c0, c1) (period = ticks of one repetition of the op table), stopping early at
 * stop_ticks, at the first failure, or at a period boundary once max_wall seconds of wall time
 * have passed (<= 0: no limit) or a sampler's chunk could not hold the next period's samples, so
 * the caller regains control regularly (Ctrl-C, observers). Returns the period reached: c1 when
 * done, less when stopped early (resume from there) or by a failure (state->status). */
int64_t cosim_run_periods(const CosimLoop *loop, int64_t c0, int64_t c1, double max_wall, CosimState *state);

/* One row of the layout table: a field's offsetof and sizeof, or (field NULL) the struct's sizeof. */
typedef struct {
    const char *structure;
    const char *field;
    int64_t offset, size;
} CosimFieldLayout;

/* The layout of every field of CosimTransfer, CosimHistory, CosimSampler, CosimInputTable, CosimState,
 * CosimParallel, CosimGroupRun, CosimGroups and CosimLoop
 * as this library was compiled, *count rows: the Python binding compares its ctypes mirror with it
 * field by field when it loads the library. A field added to one of those structs gets its row in
 * cosim_loop.c's table (tests/engine/test_native_layout.py checks that every field above has one). */
const CosimFieldLayout *cosim_struct_layout(int64_t *count);

#endif

/* The version-neutral core of every MRobot FMU: one instance, its states, its values by type, the
 * one step transaction with rollback, FMU snapshots and their serialization, and logging, in types
 * of its own. The FMI layers (fmi2_layer.c, fmi3_layer.c, fmi3_scheduled.c) are thin translations:
 * each entry point checks its row of its standard's state table (fmu_begin), converts its arguments
 * and calls the core, so both FMI versions compute bit for bit the same numbers and log the same
 * lines, each under the name of the function the importer called.
 *
 * The model's side of the contract is fmu_instance.h (which includes this file).
 *
 * Two kinds of error:
 *  - a refused argument (unknown value reference, non-finite or out-of-range value, a call in the
 *    wrong state, a bad step size): FMU_ERROR with a log line, and nothing changes, so the importer
 *    can correct the call and go on;
 *  - a failure of the model during a step (e.g. a non-finite result): FMU_ERROR and the instance
 *    enters the error state, from which only a reset, setting an FMU state or freeing the instance
 *    lead out. The values are rolled back to the last successful communication point, so what a get
 *    reports there (allowed in the error state, for debugging) is finite and consistent with the
 *    last successful time; the log line says what failed and where.
 */
#ifndef FMU_CORE_H
#define FMU_CORE_H

#include <stddef.h>
#include <stdint.h>

#include "variables.h"
#include "capabilities.h"
#include "model.h"

/* FMI 3.0's own types (Float32, Int8 .. UInt64 but Int32, Binary; an Enumeration's values are
 * Int64's): a model that has some says so in its variables.h (FMU_FMI3_TYPES and their counts); a
 * model of FMI 2.0's four kinds has none of them. */
#ifndef FMU_FMI3_TYPES
#define NUM_FLOAT32 0
#define NUM_INT8    0
#define NUM_UINT8   0
#define NUM_INT16   0
#define NUM_UINT16  0
#define NUM_UINT32  0
#define NUM_INT64   0
#define NUM_UINT64  0
#define NUM_BINARY  0
#endif

/* The status of a call, numbered as both FMI versions number theirs (fmi2Status, fmi3Status). */
typedef enum { FMU_OK, FMU_WARNING, FMU_DISCARD, FMU_ERROR, FMU_FATAL } FmuStatus;

/* The interface an instance was instantiated for, numbered as fmi2Type numbers them. */
typedef enum { FMU_MODEL_EXCHANGE, FMU_CO_SIMULATION } FmuInterface;

/* The states an instance can be in: the union of the FMI 2.0 Co-Simulation and Model Exchange
 * state machines (FMI 3.0's are the same states under other names, fmi3_states.h). doStep is
 * synchronous, so the standard's stepInProgress, stepFailed and stepCanceled never occur. */
typedef enum {
    STATE_INSTANTIATED = 1 << 0,
    STATE_INITIALIZATION = 1 << 1,
    STATE_STEP_COMPLETE = 1 << 2,
    STATE_TERMINATED = 1 << 3,
    STATE_ERROR = 1 << 4,
    STATE_EVENT_MODE = 1 << 5,
    STATE_CONTINUOUS_TIME_MODE = 1 << 6,
    /* FMI 3.0, a model with structural parameters: entered from Instantiated (Configuration Mode) or
     * from Step Mode or Event Mode (Reconfiguration Mode); exited back to where it was entered from */
    STATE_CONFIGURATION = 1 << 7,
    STATE_RECONFIGURATION = 1 << 8
} FmuState;
enum { NUM_FMU_STATES = 9 };

/* the states of one interface only */
#define CO_SIMULATION_STATES  STATE_STEP_COMPLETE
#define MODEL_EXCHANGE_STATES (STATE_EVENT_MODE | STATE_CONTINUOUS_TIME_MODE)

#define ARRAY_LEN(n) ((n) > 0 ? (n) : 1)

#ifndef NUM_CLOCKS
#define NUM_CLOCKS 0 /* a build without clocks (variables.h of Scheduled Execution defines it) */
#endif
#ifndef NUM_CS_CLOCKS
#define NUM_CS_CLOCKS 0 /* no clocks in Co-Simulation (variables.h of a model with MODEL_HAS_CS_CLOCKS defines it) */
#endif

/* An input clock's kind: FMI 3.0 intervalVariability (fmugen's CLOCK_KINDS). */
typedef enum {
    FMU_CLOCK_CONSTANT,
    FMU_CLOCK_FIXED,
    FMU_CLOCK_TUNABLE,
    FMU_CLOCK_CHANGING,
    FMU_CLOCK_COUNTDOWN,
    FMU_CLOCK_TRIGGERED
} FmuClockKind;

/* What the next fmi3GetIntervalDecimal says of a clock (the numbers of fmi3IntervalQualifier). */
enum { FMU_INTERVAL_NOT_YET_KNOWN = 0, FMU_INTERVAL_UNCHANGED = 1, FMU_INTERVAL_CHANGED = 2 };

/* A clock at run time: its interval [s] (periodic: between ticks; changing and countdown: from the
 * activation that set it to the next tick) and the qualifier the importer is told next. */
typedef struct {
    double interval;
    int qualifier;
} FmuClockState;

/* Everything an FMU state must capture, as plain data (strings are kept beside it). */
typedef struct {
    double time;
    FmuState state;
    int parameters_dirty;    /* a parameter changed since model_apply_parameters last ran */
    int outputs_dirty;       /* a value changed in initialization mode since outputs were computed */
    int terminate_requested; /* the model ended the simulation (fmu_request_termination), at `time` */
    double termination_time; /* [s] the time it asked to end at, while the step that asked is taken */
    int event_pending;       /* FMI 3.0 Co-Simulation: the step ended before an event, for the importer's */
    double event_time;       /* Event Mode (fmu_return_at_event), at this time [s] */
    double r[ARRAY_LEN(NUM_REAL)];
    int i[ARRAY_LEN(NUM_INTEGER)];
    int b[ARRAY_LEN(NUM_BOOLEAN)];
    /* FMI 3.0's own types, each in the C type of its FMI 3.0 values */
    float f32[ARRAY_LEN(NUM_FLOAT32)];
    int8_t i8[ARRAY_LEN(NUM_INT8)];
    uint8_t u8[ARRAY_LEN(NUM_UINT8)];
    int16_t i16[ARRAY_LEN(NUM_INT16)];
    uint16_t u16[ARRAY_LEN(NUM_UINT16)];
    uint32_t u32[ARRAY_LEN(NUM_UINT32)];
    int64_t i64[ARRAY_LEN(NUM_INT64)];
    uint64_t u64[ARRAY_LEN(NUM_UINT64)];
    FmuClockState clocks[ARRAY_LEN(NUM_CLOCKS)]; /* Scheduled Execution (fmi3_scheduled.c) */
    int cs_clocks[ARRAY_LEN(NUM_CS_CLOCKS)];     /* Co-Simulation: clock CLOCK_<name> is active (Event Mode) */
    ModelData model;
#ifdef MODEL_HAS_PLAN
    /* last: a step's rollback point is the part before it (fmu_core.c, transaction) */
    ModelPlan plan;
#endif
} InstanceData;

/* A Binary value: its bytes (NUL-terminated beyond `size`, like a String) and their number. */
typedef struct {
    unsigned char *data;
    size_t size;
} FmuBytes;

typedef struct FmuCallbacks FmuCallbacks;

/* The layer's log function: hands one formatted line to the importer's logger. */
typedef void FmuLogger(const FmuCallbacks *cb, const char *instance_name, FmuStatus status, const char *category,
                       const char *message);

/* What an FMI layer keeps of its importer, in the core's types. */
struct FmuCallbacks {
    FmuLogger *log;                    /* NULL: the importer gave no logger */
    void (*importer_logger)(void);     /* the importer's own logger, in the layer's type (it casts back) */
    void *environment;                 /* the importer's, handed back to its logger */
    void *(*allocate)(size_t, size_t); /* NULL: calloc */
    void (*free)(void *);              /* NULL: free */
    void (*lock_preemption)(void);     /* Scheduled Execution: around an activation; NULL: none */
    void (*unlock_preemption)(void);
    /* FMI 3.0 Co-Simulation: the importer's intermediate update callback (in the layer's type) and the
     * layer's call of it at an event inside a step (fmu_intermediate_update); NULL: none given */
    void (*importer_intermediate_update)(void);
    void (*intermediate_update)(const FmuCallbacks *cb, double time);
};

/* One get or set of the FMI 3.0 layer as it translated it (fmi3_layer.c): the kind of call (its type
 * and direction; 0: none yet), its value references and their elements in the core. A master asks
 * for the same value references every step, so the layer compares them instead of translating. */
enum { FMU_MEMO_ENTRIES = 4, FMU_MEMO_VRS = 16, FMU_MEMO_ELEMENTS = 32 };
typedef struct {
    unsigned kind;
    unsigned nvr;
    size_t nvalues;
    unsigned vr[FMU_MEMO_VRS];
    unsigned elements[FMU_MEMO_ELEMENTS];
} FmuTranslation;

typedef struct ModelInstance {
    InstanceData data;
    char *s[ARRAY_LEN(NUM_STRING)];
    FmuBytes bin[ARRAY_LEN(NUM_BINARY)];
    char *name;
    char *resource_location;
    FmuCallbacks cb;
    unsigned log_mask;
    const char *function;     /* the entry point being called, for the log lines of the call */
    InstanceData before_step; /* the transaction's rollback point (core-private; models never touch it) */
    FmuInterface type;        /* the interface it was instantiated for */
    /* FMI 3.0 Co-Simulation, as instantiated: the importer's Event Mode (eventModeUsed) and, with it and
     * earlyReturnAllowed, a step that ends at its first event for the importer to handle it there */
    int event_mode_used;
    int returns_at_events;
    int step_discarded; /* the model discarded the step it was asked for (fmu_discard_step) */
    /* the FMI 3.0 layer's recent translations, replaced in turn (no part of an FMU state) */
    FmuTranslation translations[FMU_MEMO_ENTRIES];
    unsigned next_translation;
} ModelInstance;

/* Log categories, as modelDescription.xml lists them (FMU_LOG_CATEGORIES of the generated
 * capabilities.h, from fmugen's capabilities.py): LOG_ERROR, LOG_WARNING, LOG_EVENTS, LOG_CALLS, the
 * mask bit of each in the table's order. Errors and warnings always reach the logger. */
#define FMU_LOG_BIT_INDEX(mask, name) mask##_INDEX,
enum { FMU_LOG_CATEGORIES(FMU_LOG_BIT_INDEX) NUM_LOG_CATEGORIES };
#define FMU_LOG_MASK_BIT(mask, name) mask = 1 << mask##_INDEX,
enum { FMU_LOG_CATEGORIES(FMU_LOG_MASK_BIT) };
extern const char *const FMU_LOG_CATEGORY_NAMES[NUM_LOG_CATEGORIES];

/* On a function that runs only when something is logged or refused: the compiler moves the code
 * that leads to its calls out of the hot paths, which keeps the per-step code of the FMUs (a few
 * hundred bytes each) dense in the instruction cache that the master's loop and every FMU share. */
#if defined(__GNUC__)
#define FMU_COLD __attribute__((cold))
#else
#define FMU_COLD
#endif

void fmu_log(const ModelInstance *m, FmuStatus status, unsigned category, const char *fmt, ...) FMU_COLD
#if defined(__GNUC__)
    __attribute__((format(printf, 4, 5)))
#endif
    ;
#define fmu_error(m, ...)   fmu_log((m), FMU_ERROR, LOG_ERROR, __VA_ARGS__)
#define fmu_warning(m, ...) fmu_log((m), FMU_WARNING, LOG_WARNING, __VA_ARGS__)
#define fmu_event(m, ...)   fmu_log((m), FMU_OK, LOG_EVENTS, __VA_ARGS__)

/* The name of the entry point being called ("fmi2DoStep", "fmi3ActivateModelPartition", ...), for
 * a log line of the model's that names the call. */
static inline const char *fmu_function(const ModelInstance *m) { return m->function ? m->function : "?"; }

/* Name of a Real variable by value reference, for messages. */
const char *fmu_real_name(unsigned vr);

/* Memory through the importer's callbacks (calloc/free when it gave none). */
void *fmu_calloc(const ModelInstance *m, size_t count, size_t size);
void fmu_free(const ModelInstance *m, void *p);
/* FMU_ERROR with the line "<function>: out of memory". */
FmuStatus fmu_out_of_memory(const ModelInstance *m) FMU_COLD;

/* ------------------------------------------------------------------------- the layers' interface */

/* How a layer names the states of its standard in the line refusing a call: "<function> may not be
 * called in <prefix><name> (<reference>)". */
typedef struct {
    const char *prefix;                               /* before the state's name */
    const char *const *names;                         /* by state bit; NULL: the core's (FMI 2.0's) names */
    const char *(*reference)(const ModelInstance *m); /* the standard's section of that state machine */
} FmuStateMachine;

/* The first thing an entry point with an instance does: NULL or a state outside `states` (the
 * function's row of the layer's state table) is refused (0, logged); otherwise the call is named
 * `function` for its log lines (and logged under logCalls), and 1. */
int fmu_begin(ModelInstance *m, unsigned states, const char *function, const FmuStateMachine *machine);

/* FMU_ERROR with the line "<function>: <why>" for a call the build refuses (`instance` may be NULL). */
FmuStatus fmu_refuse(void *instance, const char *function, const char *why) FMU_COLD;

/* An entry point refused in every state: it returns the layer's error status (`Status`) with the
 * line "<function>: <FMU_REFUSAL_function>" (capabilities.h). Its first parameter must be named
 * `instance`; it ignores the others. A build whose capability table offers the function does not
 * compile: the stub and the table cannot disagree. */
#define FMU_REFUSED_FUNCTION(Status, function, ...)                                   \
    typedef char function##_is_refused_by_this_build[FMU_OFFERS_##function ? -1 : 1]; \
    Status function(__VA_ARGS__) { return (Status)fmu_refuse(instance, #function, FMU_REFUSAL_##function); }

/* The first line of an entry point a build may refuse in every state (capabilities.h): the layer's
 * error status with the line "<function>: <why>" unless the build offers it. The instance parameter
 * is `instance`. */
#define FMU_REFUSE_UNLESS_OFFERED(Status, function) \
    if (!FMU_OFFERS_##function) return (Status)fmu_refuse(instance, #function, FMU_REFUSAL_##function)

/* An instantiation refused before there is an instance: the line goes straight to the importer. */
void *fmu_refuse_instantiation(const FmuCallbacks *cb, const char *function, const char *why) FMU_COLD;

/* A new instance in state instantiated with the start values; NULL (logged, `function` naming the
 * call) for a missing name, an interface the model lacks, another build's token, or no memory. */
ModelInstance *fmu_instantiate(const char *function, const FmuCallbacks *cb, FmuInterface type, const char *name,
                               const char *token, const char *resource_location, int logging_on);
void fmu_free_instance(ModelInstance *m);

/* Is the instance one of `type`? 0 with a line naming the call when not (a function of one interface
 * whose row holds a state both interfaces share). */
int fmu_of_interface(const ModelInstance *m, FmuInterface type);

FmuStatus fmu_set_debug_logging(ModelInstance *m, int logging_on, size_t n_categories, const char *const categories[]);
const char *fmu_state_name(FmuState state);

/* modes */
FmuStatus fmu_setup_experiment(ModelInstance *m, double start_time, int stop_time_defined, double stop_time);
FmuStatus fmu_enter_initialization(ModelInstance *m);
FmuStatus fmu_exit_initialization(ModelInstance *m);
FmuStatus fmu_terminate(ModelInstance *m);
FmuStatus fmu_reset(ModelInstance *m);
/* FMI 3.0 Configuration Mode (from Instantiated) and Reconfiguration Mode (from Step Mode or Event
 * Mode), where structural parameters are set; leaving it, the arrays they size take their new size. */
FmuStatus fmu_enter_configuration(ModelInstance *m);
FmuStatus fmu_exit_configuration(ModelInstance *m);

/* values, by the core's value references (one per element); every value is checked before any is stored */
FmuStatus fmu_get_reals(ModelInstance *m, const unsigned vr[], size_t nvr, double values[]);
FmuStatus fmu_get_integers(ModelInstance *m, const unsigned vr[], size_t nvr, int values[]);
FmuStatus fmu_get_booleans(ModelInstance *m, const unsigned vr[], size_t nvr, int values[]);
FmuStatus fmu_get_strings(ModelInstance *m, const unsigned vr[], size_t nvr, const char *values[]);
FmuStatus fmu_set_reals(ModelInstance *m, const unsigned vr[], size_t nvr, const double values[]);
FmuStatus fmu_set_integers(ModelInstance *m, const unsigned vr[], size_t nvr, const int values[]);
FmuStatus fmu_set_booleans(ModelInstance *m, const unsigned vr[], size_t nvr, const int values[]);
FmuStatus fmu_set_strings(ModelInstance *m, const unsigned vr[], size_t nvr, const char *const values[]);
/* FMI 3.0's own numbers, listed once for the core and the FMI 3.0 layer: X(FMI 3.0 type name, the
 * layer's type tag, the core's accessor suffix, the C type of its values, its count, its storage in
 * ModelData, its variable type). */
#define FMU_FMI3_NUMBERS(X)                                                   \
    X(Float32, FMI3_FLOAT32, float32s, float, NUM_FLOAT32, f32, FLOAT32_TYPE) \
    X(Int8, FMI3_INT8, int8s, int8_t, NUM_INT8, i8, INT8_TYPE)                \
    X(UInt8, FMI3_UINT8, uint8s, uint8_t, NUM_UINT8, u8, UINT8_TYPE)          \
    X(Int16, FMI3_INT16, int16s, int16_t, NUM_INT16, i16, INT16_TYPE)         \
    X(UInt16, FMI3_UINT16, uint16s, uint16_t, NUM_UINT16, u16, UINT16_TYPE)   \
    X(UInt32, FMI3_UINT32, uint32s, uint32_t, NUM_UINT32, u32, UINT32_TYPE)   \
    X(Int64, FMI3_INT64, int64s, int64_t, NUM_INT64, i64, INT64_TYPE)         \
    X(UInt64, FMI3_UINT64, uint64s, uint64_t, NUM_UINT64, u64, UINT64_TYPE)
/* fmu_get_float32s, fmu_set_float32s, ... each in the C type of its values */
#define FMU_NUMBER_ACCESS(T, tag, name, CType, count, storage, type)                             \
    FmuStatus fmu_get_##name(ModelInstance *m, const unsigned vr[], size_t nvr, CType values[]); \
    FmuStatus fmu_set_##name(ModelInstance *m, const unsigned vr[], size_t nvr, const CType values[]);
FMU_FMI3_NUMBERS(FMU_NUMBER_ACCESS)
#undef FMU_NUMBER_ACCESS
/* Binary values: the importer's get sees the instance's bytes until the next call that changes them;
 * a set copies them */
FmuStatus fmu_get_binaries(ModelInstance *m, const unsigned vr[], size_t nvr, size_t sizes[],
                           const unsigned char *values[]);
FmuStatus fmu_set_binaries(ModelInstance *m, const unsigned vr[], size_t nvr, const size_t sizes[],
                           const unsigned char *const values[]);

/* FMU snapshots (an FMI FMU state) and their serialization: `*state` NULL or a snapshot of this build */
FmuStatus fmu_get_snapshot(ModelInstance *m, void **state);
FmuStatus fmu_set_snapshot(ModelInstance *m, void *state);
FmuStatus fmu_free_snapshot(ModelInstance *m, void **state);
FmuStatus fmu_serialized_size(ModelInstance *m, void *state, size_t *size);
FmuStatus fmu_serialize(ModelInstance *m, void *state, char bytes[], size_t size);
FmuStatus fmu_deserialize(ModelInstance *m, const char bytes[], size_t size, void **state);

/* The one transaction: a step of h from t (fmu_do_step) or the partition of clock `clock` at t
 * (fmu_activate_partition, Scheduled Execution). A tunable parameter set since is applied first; the
 * model then advances. FMU_OK or FMU_WARNING (the model's warning: the step is taken) on success;
 * FMU_ERROR otherwise, with nothing changed when the model refused (or the arguments were bad), and
 * the values rolled back and the instance in the error state when it failed. */
FmuStatus fmu_do_step(ModelInstance *m, double t, double h);
/* Has the model ended the simulation (fmu_request_termination)? Then the instance's time is the time
 * it ended at, and a further step is refused. */
static inline int fmu_termination_requested(const ModelInstance *m) { return m->data.terminate_requested; }
FmuStatus fmu_activate_partition(ModelInstance *m, int clock, double t);

/* Model Exchange: the continuous states (NUM_STATES of them), checked against the declared length */
int fmu_check_vector(const ModelInstance *m, const void *array, size_t n, size_t expected);
FmuStatus fmu_set_time(ModelInstance *m, double time);
FmuStatus fmu_set_continuous_states(ModelInstance *m, const double x[], size_t nx);
FmuStatus fmu_get_continuous_states(ModelInstance *m, double x[], size_t nx);
FmuStatus fmu_get_derivatives(ModelInstance *m, double derivatives[], size_t nx);
FmuStatus fmu_get_nominals(ModelInstance *m, double nominals[], size_t nx);
FmuStatus fmu_get_event_indicators(ModelInstance *m, double indicators[], size_t ni);
/* After an integrator step: does the model ask for event mode (a step event,
 * model_completed_integrator_step)? Never for a model without step events. */
FmuStatus fmu_completed_integrator_step(ModelInstance *m, int *enter_event_mode);

/* What an event update (fmi2NewDiscreteStates, fmi3UpdateDiscreteStates) reports besides the
 * termination request (fmu_termination_requested): the update ends the event iteration at once. */
typedef struct {
    int states_changed;          /* the continuous states jumped (valuesOfContinuousStatesChanged) */
    int next_event_time_defined; /* a time event is due at next_event_time */
    double next_event_time;      /* [s] */
} FmuEventUpdate;

/* The model's event update at the current time, in event mode (model_update_discrete_states): the
 * outputs follow it; FMU_ERROR (logged) when the model fails it. */
FmuStatus fmu_update_discrete_states(ModelInstance *m, FmuEventUpdate *update);
FmuStatus fmu_enter_event_mode(ModelInstance *m);
FmuStatus fmu_enter_continuous_time_mode(ModelInstance *m);
/* FMI 3.0 Co-Simulation with event mode: back to Step Mode after the importer's event handling */
FmuStatus fmu_enter_step_mode(ModelInstance *m);

#endif

/* TestCsClocks' internal data: the clocked outputs of its input clocks as the last event update
 * committed them (an activation computes the new ones from these, fmi3UpdateDiscreteStates commits). */
#ifndef MODEL_H
#define MODEL_H

/* model_update_discrete_states: the clocks' Event Mode */
#define MODEL_HAS_EVENTS 1
/* model_outputs: an input clock's activation computes its clocked outputs on the next get */
#define MODEL_HAS_OUTPUTS 1

typedef struct {
    double sampled; /* [V] */
    int n_samples;
    double trigger_sum; /* [s] */
    int n_triggers;
    int n_fixed, n_tunable, n_changing, n_countdown, n_echo;
} ModelData;

#endif

/* TestBouncingBall's internal data: the states h, v are its outputs; whether the kick is done. */
#ifndef MODEL_H
#define MODEL_H

/* model_update_discrete_states: a bounce (state event) and the kick (time event) */
#define MODEL_HAS_EVENTS 1
/* model_completed_integrator_step: a step event below h_mark (Model Exchange) */
#define MODEL_HAS_STEP_EVENTS 1

typedef struct {
    int kicked; /* the time event at t_kick has happened */
    int marked; /* the step event of this fall (below h_mark) has happened */
} ModelData;

#endif

/* MRobotSupervisor's internal data: the nominal arm and the IK warm start, and the plan (plain data). */
#ifndef MODEL_H
#define MODEL_H

#include "ik.h"
#include "mrobot.h"
#include "trajectory.h"

/* The plan (model_initialize): the path and its timeline, read-only in a step (fmu_instance.h) */
#define MODEL_HAS_PLAN 1
typedef struct {
    Path path;
    Timeline tl;
    double q_start[3]; /* IK solution at the first waypoint: end of the approach [rad] */
    double q_end[3];   /* IK solution at the last waypoint: start of the return [rad] */
} ModelPlan;

typedef struct {
    /* from the parameters (model_apply_parameters) */
    MRobotParams arm; /* the nominal arm: same parameter group as the MRobotArm FMU */
    IkSettings ik;
    double u[3], v[3]; /* orthonormal axes of the built-in letter's plane (width, height) [1] */
    /* the IK warm start: the solution at path time t_ik (continued along the path) */
    double q_ik[3]; /* [rad] */
    double t_ik;    /* absolute time of q_ik [s] */
    int reported;   /* status bits last reported in the log (to log changes, not every step) */
} ModelData;

#endif

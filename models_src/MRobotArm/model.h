/* MRobotArm's internal data: the parameters in C form and the mechanical state. */
#ifndef MODEL_H
#define MODEL_H

#include "mrobot.h"

typedef struct {
    MRobotParams p;
    double q[3], dq[3]; /* state: joint angle [rad] and rate [rad/s] */
} ModelData;

#endif

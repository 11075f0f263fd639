/* TestTerminate has no state: its output is a function of time, until the time it ends at. */
#ifndef MODEL_H
#define MODEL_H

typedef struct {
    int unused; /* C99 forbids an empty struct */
} ModelData;

#endif

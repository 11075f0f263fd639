/* TestClocks' internal data: nothing beyond its outputs (the counts and times are outputs). */
#ifndef MODEL_H
#define MODEL_H

typedef struct {
    int unused;
} ModelData;

#endif

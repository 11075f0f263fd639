/* Reading a waypoint path from a CSV file. */
#ifndef WAYPOINTS_H
#define WAYPOINTS_H

#include <stddef.h>

#include "trajectory.h"

/* Read `filename` into `path`. Format: one waypoint per line "t, x, y, z" (t [s] from the first
 * waypoint: first t = 0, strictly increasing; x, y, z [m]); blank lines and lines starting with '#'
 * are skipped; the first data line may be the header "t,x,y,z". Returns 1 on success; otherwise 0
 * with a message naming the file, the line and the offending value in msg. `path` may be partly
 * written on failure: read into a scratch Path. */
int waypoints_read_csv(const char *filename, Path *path, char *msg, size_t msg_size);

#endif

/* Status codes of the cspr core. Every fallible function returns one; cspr_status_message() gives the text. */
#ifndef CSPR_STATUS_H
#define CSPR_STATUS_H

typedef enum {
    CSPR_OK = 0,                 /* success: tensions admissible, polygon of positive area */
    CSPR_DEGENERATE = 1,         /* success, but the feasible polygon is a segment or a point: tensions admissible, no margin */
    CSPR_INFEASIBLE = 2,         /* no tensions in [t_min, t_max] produce the wrench (empty polygon) */
    CSPR_INVALID_INPUT = 3,      /* non-finite number, t_min >= t_max, bad size, NULL pointer */
    CSPR_RANK_DEFICIENT = 4,     /* W has rank < 6: the pose is singular */
    CSPR_UNSUPPORTED = 5,        /* the method does not support this number of cables */
    CSPR_ITERATION_LIMIT = 6,    /* the polygon walk did not close within its bound (numerical trouble) */
    CSPR_BOUNDS_VIOLATED = 7,    /* closed-form method: its solution leaves [t_min, t_max] (problem may still be feasible) */
    CSPR_DEGENERATE_GEOMETRY = 8 /* a cable of zero length or coincident attachment points */
} cspr_status;

#define CSPR_STATUS_COUNT 9

/* Short machine name ("ok", "infeasible", ...) and a human sentence; never NULL. */
const char *cspr_status_name(int status);
const char *cspr_status_message(int status);

/* True for the statuses whose tensions may be used (CSPR_OK, CSPR_DEGENERATE). */
int cspr_status_is_success(int status);

#endif

/* Message table of the cspr status codes. */
#include "cspr/status.h"

static const char *const STATUS_NAMES[CSPR_STATUS_COUNT] = {
    "ok", "degenerate", "infeasible", "invalid_input", "rank_deficient",
    "unsupported", "iteration_limit", "bounds_violated", "degenerate_geometry",
};

static const char *const STATUS_MESSAGES[CSPR_STATUS_COUNT] = {
    "success",
    "success: the feasible polygon is a segment or a point, tensions admissible but without margin",
    "infeasible: no tensions within [t_min, t_max] produce the requested wrench",
    "invalid input: non-finite or out-of-range value, t_min >= t_max, or wrong size",
    "rank deficient: the wrench matrix has rank < 6 (singular pose)",
    "unsupported: this method needs m = 8 cables (degree of redundancy 2)",
    "iteration limit: the polygon walk did not close within its bound (numerical trouble)",
    "bounds violated: the closed-form solution leaves [t_min, t_max] (the problem may still be feasible)",
    "degenerate geometry: a cable has zero length",
};

const char *cspr_status_name(int status)
{
    if (status < 0 || status >= CSPR_STATUS_COUNT) return "unknown";
    return STATUS_NAMES[status];
}

const char *cspr_status_message(int status)
{
    if (status < 0 || status >= CSPR_STATUS_COUNT) return "unknown status code";
    return STATUS_MESSAGES[status];
}

int cspr_status_is_success(int status) { return status == CSPR_OK || status == CSPR_DEGENERATE; }

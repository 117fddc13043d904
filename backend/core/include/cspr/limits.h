/* Fixed sizes of the cspr core: no allocation after init, so every array has a compile-time bound. */
#ifndef CSPR_LIMITS_H
#define CSPR_LIMITS_H

#define CSPR_DOF 6                  /* platform degrees of freedom */
#define CSPR_MAX_CABLES 16          /* m <= 16 */
#define CSPR_MAX_NULL (CSPR_MAX_CABLES - CSPR_DOF)
#define CSPR_MAX_HALFPLANES (2 * CSPR_MAX_CABLES)
#define CSPR_MAX_VERTICES (2 * CSPR_MAX_CABLES) /* a polygon cut by 2m half-planes has at most 2m vertices */

#endif

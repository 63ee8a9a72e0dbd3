/* GS_CDEF — the one error enum of the C core: 0 is OK, negatives are specific. */
#ifndef GS_ERROR_H
#define GS_ERROR_H

typedef enum {
    GS_OK = 0,
    GS_E_PARAM = -1,      /* a parameter is out of its documented range */
    GS_E_RANGE = -2,      /* an index or size exceeds a GS_MAX_* limit */
    GS_E_AGAIN = -3,      /* nothing to read / would block (not a fault) */
    GS_E_IO = -4,         /* an OS call failed; errno holds the reason */
    GS_E_URL = -5,        /* a bus URL is malformed or names an unknown transport */
    GS_E_CLOSED = -6,     /* the peer (hub, socket) went away */
    GS_E_FRAME = -7,      /* a malformed frame (size, DLC, id) */
    GS_E_STATE = -8       /* the call is not valid in the object's current state */
} gs_err_t;

#endif

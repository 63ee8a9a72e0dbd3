/* GS_CDEF — all compile-time maxima of the C core, in one place. */
#ifndef GS_LIMITS_H
#define GS_LIMITS_H

#define GS_MAX_HARMONICS 16     /* adaptive-oscillator harmonics K */
#define GS_MAX_KERNELS 256      /* kernel-filter kernels N */
#define GS_MAX_CAN_FILTERS 32   /* kernel / hub receive filters per bus */
#define GS_MAX_NODES 16         /* CAN nodes the controller supervises */
#define GS_MAX_JOINTS 2         /* assisted joints (one per leg) */
#define GS_MAX_PROFILE 64       /* points of a phase-indexed table (torque, k(phi), b(phi)) */
#define GS_MAX_RX_PER_TICK 64   /* received frames the RT loop handles per tick */
#define GS_MAX_TICK_RING 8192   /* tick records the RT loop can buffer for Python */
#define GS_MAX_FRAME_RING 65536 /* CAN frame records the RT loop can buffer */
#define GS_MAX_EVENT_RING 1024  /* supervisor event records the RT loop can buffer */
#define GS_MAX_HUB_MEMBERS 64   /* members of one userspace CAN hub */
#define GS_HUB_QUEUE 64         /* wire mode: frames queued per member before drops */

#endif

/* GS_CDEF — numbers as Python's json module writes them, for the emulator's truth log.
 *
 * gs_emu_json_double writes repr(float) (the shortest decimal that reads back as the
 * same double, the closest one when several are as short; exponent form when the
 * decimal point is before the 4th digit after it or after the 16th digit; ".0" on
 * integral values), or "null" for NaN and infinity (what gaitsync.mcaplog.sanitize
 * makes of them). So a truth record built in C has exactly the bytes
 * json.dumps(record, separators=(",", ":")) gives in Python.
 *
 * Method: the shortest repr is the first of 15, 16, 17 correctly rounded significant
 * digits that reads back (at most one 15-digit decimal lies within half an ulp of a
 * double). For 1e-6 <= |x| < 2^53 with a mantissa that is not a power of two, digits
 * and the read-back test are exact 128-bit integer arithmetic; other values take
 * snprintf / strtod for the same test.
 */
#ifndef GS_EMU_JSON_H
#define GS_EMU_JSON_H

#include <stddef.h>
#include <stdint.h>

#define GS_EMU_JSON_NUM_MAX 32     /* longest number written, with the NUL */

/* repr(x) or "null" into out (>= GS_EMU_JSON_NUM_MAX bytes, NUL-terminated);
 * returns its length. */
size_t gs_emu_json_double(char *out, double x);
/* A decimal integer. */
size_t gs_emu_json_int(char *out, int64_t v);

#endif

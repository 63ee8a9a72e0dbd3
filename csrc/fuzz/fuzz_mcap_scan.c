/* libFuzzer harness for the log tools' MCAP record scanner (gs_mcap_scan and
 * gs_mcap_check_messages in csrc/gs_mcap.c): the first thing that reads a log file,
 * from any source, with lengths straight from the file.
 *
 * Input: the file's bytes (seeds: real daemon logs, whole and cut). The scan starts
 * after the 8-byte magic (whatever is there) and is resumed, as mcaplog.py does, with
 * a small row buffer.
 *
 * Checked, beyond memory safety (ASan) and undefined behaviour (UBSan):
 *   - rows are in file order, each inside the file: offset + 9 + length <= size;
 *   - a chunk's records lie inside its body; a row marked bad is no chunk's data;
 *   - the scan stops at the first record that does not fit (a cut file) or after a
 *     footer, and *next is the end of the last whole record;
 *   - gs_mcap_check_messages never reports more records than fit, for any record
 *     size and channel.
 * A violated property aborts (a finding).
 *
 * Build and run: csrc/fuzz/run-fuzz.sh --target mcap_scan (tests/fuzz). */
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "gs_mcap.h"

#define REQUIRE(cond)                                                                     \
    do {                                                                                  \
        if (!(cond)) {                                                                    \
            fprintf(stderr, "fuzz_mcap_scan: property violated: %s (line %d)\n", #cond,  \
                    __LINE__);                                                            \
            abort();                                                                      \
        }                                                                                 \
    } while (0)

#define ROWS 7

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    uint8_t *buf = malloc(size ? size : 1);     /* exact size: ASan sees overreads */
    REQUIRE(buf != NULL);
    memcpy(buf, data, size);
    gs_mcap_rec_t rows[ROWS];
    uint64_t pos = 8, next = 0, last_end = 8;
    int footer = 0;
    for (int round = 0; round < 100000; round++) {
        uint64_t n = gs_mcap_scan(buf, size, pos, rows, ROWS, &next);
        REQUIRE(n <= ROWS);
        for (uint64_t i = 0; i < n; i++) {
            const gs_mcap_rec_t *r = &rows[i];
            REQUIRE(r->offset == last_end);
            REQUIRE(r->length <= size && r->offset + 9 + r->length <= size);
            last_end = r->offset + 9 + r->length;
            if (r->opcode == 0x06 && !r->bad) {
                REQUIRE(r->data_offset >= r->offset + 9);
                REQUIRE(r->data_offset + r->data_length <= last_end);
            }
            if (r->bad)
                REQUIRE(r->data_length == 0);
            if (r->opcode == 0x02) {
                footer = 1;
                REQUIRE(i == n - 1);
            }
        }
        REQUIRE(next == last_end);
        if (n < ROWS || footer)
            break;
        pos = next;
    }
    /* after the scan: what is left does not hold a whole record (or a footer ended it) */
    if (!footer && next <= size && size - next >= 9) {
        uint64_t len;
        memcpy(&len, buf + next + 1, 8);
        REQUIRE(len > size - next - 9);
    }
    /* the bulk message check, with a record size and channel from the data */
    if (size >= 3) {
        uint64_t rec = 9 + 22 + 4 + (buf[0] % 64);
        uint32_t ch = buf[1] | (uint32_t)buf[2] << 8;
        static const uint8_t hdr[4] = {0, 1, 0, 0};
        uint64_t k = gs_mcap_check_messages(buf, size, rec, ch, hdr);
        REQUIRE(k <= size / rec);
    }
    free(buf);
    return 0;
}

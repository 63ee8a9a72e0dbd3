/* GS_CDEF — a scanner of an MCAP file's top-level records, for the log tools.
 * Python (daemon/mcaplog.py) reads a log through mmap; walking its records one by one
 * in Python costs about a microsecond each, and an hour of daemon log has ~430 k of
 * them (a chunk and its message index per channel every 50 ms). gs_mcap_scan walks
 * them in C and returns one row per record, with the fields the reader needs to pick
 * the chunks of the channels it wants without parsing them in Python.
 * Format: https://mcap.dev/spec (records are opcode u8, length u64 LE, body). */
#ifndef GS_MCAP_H
#define GS_MCAP_H

#include <stdint.h>

/* One top-level record. */
typedef struct {
    uint64_t offset;      /* file offset of the record's opcode byte */
    uint64_t length;      /* body length, bytes */
    uint64_t data_offset; /* Chunk: file offset of its (compressed) records; else 0 */
    uint64_t data_length; /* Chunk: length of those records, bytes; else 0 */
    uint64_t usize;       /* Chunk: uncompressed size; MessageIndex: entries; else 0 */
    uint32_t opcode;      /* MCAP opcode */
    uint32_t channel;     /* MessageIndex, Message: channel id; else 0 */
    uint32_t compression; /* Chunk: GS_MCAP_COMP_*; else 0 */
    uint32_t bad;         /* 1: the body is shorter than its fixed fields (damaged) */
} gs_mcap_rec_t;

#define GS_MCAP_COMP_NONE 0
#define GS_MCAP_COMP_ZSTD 1
#define GS_MCAP_COMP_LZ4 2
#define GS_MCAP_COMP_OTHER 3

/* Scan from byte pos of buf (len bytes; pos is normally 8, after the magic) and write
 * up to max rows to out. Stops after a Footer record, at a record that does not fit
 * in the buffer (a truncated file), or when out is full. *next is the offset after
 * the last whole record scanned (call again from there when the return equals max).
 * Returns the number of rows written. */
uint64_t gs_mcap_scan(const uint8_t *buf, uint64_t len, uint64_t pos, gs_mcap_rec_t *out,
                      uint64_t max, uint64_t *next);

/* Check that buf (len bytes, a multiple of rec_size) holds len / rec_size Message
 * records of channel, each rec_size bytes in all (opcode and length included), whose
 * data starts with the 4 bytes of hdr (e.g. the CDR encapsulation header). Returns the
 * number of records when all are, else the index of the first that is not. */
uint64_t gs_mcap_check_messages(const uint8_t *buf, uint64_t len, uint64_t rec_size,
                                uint32_t channel, const uint8_t *hdr);

#endif

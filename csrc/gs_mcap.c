/* Top-level MCAP record scanner (see gs_mcap.h). */
#include "gs_mcap.h"

#include <string.h>

#define OP_FOOTER 0x02
#define OP_MESSAGE 0x05
#define OP_CHUNK 0x06
#define OP_MESSAGE_INDEX 0x07

static uint64_t rd64(const uint8_t *p)
{
    uint64_t v;
    memcpy(&v, p, 8);   /* little-endian host (x86-64, aarch64) like the format */
    return v;
}

static uint32_t rd32(const uint8_t *p)
{
    uint32_t v;
    memcpy(&v, p, 4);
    return v;
}

static uint32_t rd16(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8);
}

/* Chunk body: start u64, end u64, uncompressed size u64, crc u32, compression string
 * (u32 length + bytes), records (u64 length + bytes). */
static void chunk_fields(const uint8_t *body, uint64_t n, uint64_t body_off, gs_mcap_rec_t *r)
{
    if (n < 32) {
        r->bad = 1;
        return;
    }
    uint64_t slen = rd32(body + 28);
    if (slen > n - 32 || n - 32 - slen < 8) {
        r->bad = 1;
        return;
    }
    const uint8_t *s = body + 32;
    if (slen == 0)
        r->compression = GS_MCAP_COMP_NONE;
    else if (slen == 4 && memcmp(s, "zstd", 4) == 0)
        r->compression = GS_MCAP_COMP_ZSTD;
    else if (slen == 3 && memcmp(s, "lz4", 3) == 0)
        r->compression = GS_MCAP_COMP_LZ4;
    else
        r->compression = GS_MCAP_COMP_OTHER;
    uint64_t dlen = rd64(body + 32 + slen);
    if (dlen > n - 40 - slen) {
        r->bad = 1;
        return;
    }
    r->usize = rd64(body + 16);
    r->data_offset = body_off + 40 + slen;
    r->data_length = dlen;
}

uint64_t gs_mcap_scan(const uint8_t *buf, uint64_t len, uint64_t pos, gs_mcap_rec_t *out,
                      uint64_t max, uint64_t *next)
{
    uint64_t n_out = 0;
    while (n_out < max && pos <= len && len - pos >= 9) {
        uint32_t op = buf[pos];
        uint64_t n = rd64(buf + pos + 1);
        if (n > len - pos - 9)
            break;                      /* cut short: truncated file */
        gs_mcap_rec_t *r = &out[n_out++];
        memset(r, 0, sizeof *r);
        r->offset = pos;
        r->length = n;
        r->opcode = op;
        const uint8_t *body = buf + pos + 9;
        if (op == OP_CHUNK) {
            chunk_fields(body, n, pos + 9, r);
        } else if (op == OP_MESSAGE_INDEX || op == OP_MESSAGE) {
            if (n < (op == OP_MESSAGE ? 22u : 6u)) {
                r->bad = 1;
            } else {
                r->channel = rd16(body);
                if (op == OP_MESSAGE_INDEX)
                    r->usize = rd32(body + 2) / 16;
            }
        }
        pos += 9 + n;
        if (op == OP_FOOTER)
            break;
    }
    *next = pos;
    return n_out;
}

uint64_t gs_mcap_check_messages(const uint8_t *buf, uint64_t len, uint64_t rec_size,
                                uint32_t channel, const uint8_t *hdr)
{
    /* Message body: channel u16, sequence u32, log time u64, publish time u64, data */
    const uint64_t head = 9 + 2 + 4 + 8 + 8;
    if (rec_size < head + 4)
        return 0;
    uint64_t n = len / rec_size;
    for (uint64_t i = 0; i < n; i++) {
        const uint8_t *r = buf + i * rec_size;
        if (r[0] != OP_MESSAGE || rd64(r + 1) != rec_size - 9 || rd16(r + 9) != channel ||
            memcmp(r + head, hdr, 4) != 0)
            return i;
    }
    return n;
}

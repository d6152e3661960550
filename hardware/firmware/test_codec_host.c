/*
 * test_codec_host.c -- host build of frame_codec.c checked against hardware/test_vectors.txt,
 * the same file the Python codec is tested with.  Usage: test_codec_host [vectors-file]
 * Prints one line per failure and a closing "N passed, N failed" line; exit 1 on any failure.
 */
#include "frame_codec.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define LINE_MAX_LEN 8192
#define BYTES_MAX 4096

static int passed, failed;

static void fail(const char *name, const char *what)
{
    printf("FAIL %s: %s\n", name, what);
    failed++;
}

static int hexval(int c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

/* Parse hex (or "-" for empty) into out; returns byte count or -1. */
static long parse_hex(const char *s, uint8_t *out, size_t cap)
{
    size_t n = 0;
    if (strcmp(s, "-") == 0) return 0;
    while (s[0] && s[1]) {
        int hi = hexval(s[0]), lo = hexval(s[1]);
        if (hi < 0 || lo < 0 || n >= cap) return -1;
        out[n++] = (uint8_t)(hi * 16 + lo);
        s += 2;
    }
    return s[0] ? -1 : (long)n;
}

typedef struct {
    int count;
    char list[1024];
    fc_frame_t last;
} collect_t;

static void collect(const fc_frame_t *f, void *ctx)
{
    collect_t *c = (collect_t *)ctx;
    char item[16];
    snprintf(item, sizeof item, "%s%u:%u", c->count ? "," : "", f->type, f->seq);
    if (strlen(c->list) + strlen(item) < sizeof c->list) strcat(c->list, item);
    c->last = *f;
    c->count++;
}

static void test_crc(char *save)
{
    char *hex = strtok_r(NULL, " \t\r\n", &save), *want = strtok_r(NULL, " \t\r\n", &save);
    static uint8_t data[BYTES_MAX];
    long n;
    unsigned long expect;
    char name[64];
    if (!hex || !want) {
        fail("crc", "malformed line");
        return;
    }
    snprintf(name, sizeof name, "crc(%.20s)", hex);
    n = parse_hex(hex, data, sizeof data);
    expect = strtoul(want, NULL, 16);
    if (n < 0) {
        fail(name, "bad hex");
        return;
    }
    if (fc_crc16(data, (size_t)n) != expect) {
        char msg[64];
        snprintf(msg, sizeof msg, "got %04X want %04lX", fc_crc16(data, (size_t)n), expect);
        fail(name, msg);
        return;
    }
    passed++;
}

static void test_frame(char *save)
{
    char *name = strtok_r(NULL, " \t\r\n", &save), *hex = strtok_r(NULL, " \t\r\n", &save);
    char *kind = strtok_r(NULL, " \t\r\n", &save);
    uint8_t data[BYTES_MAX];
    long n;
    fc_decoder_t d;
    collect_t c;
    if (!name || !hex || !kind) {
        fail("frame", "malformed line");
        return;
    }
    n = parse_hex(hex, data, sizeof data);
    if (n < 0) {
        fail(name, "bad hex");
        return;
    }
    memset(&c, 0, sizeof c);
    fc_decoder_init(&d);
    if (strcmp(kind, "ok") == 0) {
        char *tok;
        int type = atoi(strtok_r(NULL, " \t\r\n", &save)), seq = atoi(strtok_r(NULL, " \t\r\n", &save));
        int32_t want[64], got[64];
        int nwant = 0, ngot, plen;
        uint8_t payload[FC_MAX_PAYLOAD], frame[FC_MAX_FRAME];
        size_t flen;
        fc_frame_t last;
        while ((tok = strtok_r(NULL, " \t\r\n", &save)) != NULL && nwant < 64)
            want[nwant++] = (int32_t)(uint32_t)strtoll(tok, NULL, 10);
        /* decode, byte by byte, through the streaming decoder */
        {
            long i;
            for (i = 0; i < n; ++i) fc_decoder_feed(&d, data + i, 1, collect, &c);
        }
        if (c.count != 1 || d.crc_errors || d.length_errors || d.payload_errors) {
            fail(name, "did not decode as exactly one frame");
            return;
        }
        last = c.last;
        if (last.type != type || last.seq != seq) {
            fail(name, "type/seq mismatch");
            return;
        }
        ngot = fc_payload_to_fields(last.type, last.payload, last.len, got, 64);
        if (ngot != nwant || memcmp(got, want, sizeof(int32_t) * (size_t)nwant) != 0) {
            fail(name, "fields mismatch");
            return;
        }
        plen = fc_fields_to_payload((uint8_t)type, want, nwant, payload, sizeof payload);
        if (plen < 0) {
            fail(name, "fields do not encode");
            return;
        }
        flen = fc_encode(frame, sizeof frame, (uint8_t)type, (uint8_t)seq, payload, (uint8_t)plen);
        if (flen != (size_t)n || memcmp(frame, data, flen) != 0) {
            fail(name, "re-encoding differs");
            return;
        }
        passed++;
    } else if (strcmp(kind, "reject") == 0) {
        char *reason = strtok_r(NULL, " \t\r\n", &save);
        fc_decoder_feed(&d, data, (size_t)n, collect, &c);
        if (c.count != 0) {
            fail(name, "a frame that must be rejected was decoded");
            return;
        }
        if (!reason) {
            fail(name, "no reason");
            return;
        }
        if ((strcmp(reason, "crc") == 0 && d.crc_errors == 0) ||
            (strcmp(reason, "length") == 0 && d.length_errors == 0) ||
            (strcmp(reason, "payload") == 0 && d.payload_errors != 1)) {
            fail(name, "rejected, but not counted under its reason");
            return;
        }
        passed++;
    } else {
        fail(name, "unknown frame kind");
    }
}

static void test_stream(char *save)
{
    char *name = strtok_r(NULL, " \t\r\n", &save), *hex = strtok_r(NULL, " \t\r\n", &save);
    static uint8_t data[BYTES_MAX];
    long n, i;
    unsigned long want[5];
    char *seqs;
    int k;
    fc_decoder_t d;
    collect_t c;
    if (!name || !hex) {
        fail("stream", "malformed line");
        return;
    }
    for (k = 0; k < 5; ++k) {
        char *tok = strtok_r(NULL, " \t\r\n", &save);
        if (!tok) {
            fail(name, "malformed counts");
            return;
        }
        want[k] = strtoul(tok, NULL, 10);
    }
    seqs = strtok_r(NULL, " \t\r\n", &save);
    n = parse_hex(hex, data, sizeof data);
    if (n < 0 || !seqs) {
        fail(name, "bad hex or no frame list");
        return;
    }
    /* feed in chunks of 1, 3 and all bytes: the result must not depend on chunking */
    {
        size_t chunks[3] = {1, 3, (size_t)n ? (size_t)n : 1};
        int j;
        for (j = 0; j < 3; ++j) {
            memset(&c, 0, sizeof c);
            fc_decoder_init(&d);
            for (i = 0; i < n; i += (long)chunks[j]) {
                size_t len = (size_t)((n - i) < (long)chunks[j] ? (n - i) : (long)chunks[j]);
                fc_decoder_feed(&d, data + i, len, collect, &c);
            }
            if (d.frames != want[0] || d.crc_errors != want[1] || d.length_errors != want[2] ||
                d.payload_errors != want[3] || d.skipped != want[4]) {
                char msg[160];
                snprintf(msg, sizeof msg, "counts (chunk %lu) frames=%lu crc=%lu len=%lu payload=%lu skipped=%lu",
                         (unsigned long)chunks[j], (unsigned long)d.frames, (unsigned long)d.crc_errors,
                         (unsigned long)d.length_errors, (unsigned long)d.payload_errors,
                         (unsigned long)d.skipped);
                fail(name, msg);
                return;
            }
            if (strcmp(seqs, "-") == 0 ? c.count != 0 : strcmp(c.list, seqs) != 0) {
                fail(name, "decoded frame list differs");
                return;
            }
        }
    }
    passed++;
}

int main(int argc, char **argv)
{
    const char *path = argc > 1 ? argv[1] : "../test_vectors.txt";
    static char line[LINE_MAX_LEN];
    FILE *fh = fopen(path, "r");
    if (!fh) {
        printf("cannot open test vectors %s\n", path);
        return 2;
    }
    while (fgets(line, sizeof line, fh)) {
        char *save = NULL, *kind = strtok_r(line, " \t\r\n", &save);
        if (!kind || kind[0] == '#') continue;
        if (strcmp(kind, "crc") == 0) test_crc(save);
        else if (strcmp(kind, "frame") == 0) test_frame(save);
        else if (strcmp(kind, "stream") == 0) test_stream(save);
        else fail(kind, "unknown line kind");
    }
    fclose(fh);
    /* sanity: vectors must actually exist */
    if (passed + failed < 10) fail("vectors", "fewer than 10 vectors read");
    printf("%d passed, %d failed\n", passed, failed);
    return failed ? 1 : 0;
}

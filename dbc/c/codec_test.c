/*
 * C codec test: the code cantools generates from dbc/inpipe.dbc must read a recorded run
 * as the Python side does.
 *
 *   codec_test RUN.log EXPECTED.txt VECTORS.txt
 *
 * RUN.log is a candump log of an inpipe run, EXPECTED.txt the Python decode of each of
 * its frames (dbc/c_export.py), VECTORS.txt the E2E Profile 1 test vectors shared with
 * the Python tests (dbc/c/e2e_p01_vectors.txt). For every frame: the same accept/reject
 * verdict as Python (known ID, length, E2E CRC, alive counter below 15), every signal's
 * physical value equal to Python's (the same double), and the unpacked struct packed
 * again byte for byte. Exit status 0 only when everything matches.
 */
#include <ctype.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "codec_table.h"
#include "e2e_p01.h"

#define MAX_LINE 512
#define MAX_PAYLOAD 8
#define MAX_REPORTED 20
#define COUNTER_MODULO 15u

struct frame {
    uint32_t id;
    bool extended;
    bool remote;
    uint8_t data[MAX_PAYLOAD];
    size_t length;
};

static unsigned long failures;

static void fail(const char *where, unsigned long line, const char *what)
{
    failures++;
    if (failures <= MAX_REPORTED) {
        fprintf(stderr, "%s:%lu: %s\n", where, line, what);
    }
}

static int hex_nibble(char c)
{
    if (c >= '0' && c <= '9') {
        return c - '0';
    }
    c = (char)tolower((unsigned char)c);
    if (c >= 'a' && c <= 'f') {
        return c - 'a' + 10;
    }
    return -1;
}

/* Hex digits to bytes; the byte count, or -1 for an odd count or a non-hex digit. */
static long parse_hex(const char *text, uint8_t *out, size_t capacity)
{
    size_t n = strlen(text);
    size_t i;

    if (n % 2u != 0u || n / 2u > capacity) {
        return -1;
    }
    for (i = 0u; i < n / 2u; i++) {
        int hi = hex_nibble(text[2u * i]);
        int lo = hex_nibble(text[2u * i + 1u]);
        if (hi < 0 || lo < 0) {
            return -1;
        }
        out[i] = (uint8_t)((hi << 4) | lo);
    }
    return (long)(n / 2u);
}

/* "(time) channel ID#DATA [R|T]" to a frame; false when the line is not one. */
static bool parse_candump(const char *line, struct frame *f)
{
    double stamp;
    char channel[64];
    char body[64];
    const char *hash;
    char *end;
    long length;
    size_t id_digits;

    if (sscanf(line, "(%lf) %63s %63s", &stamp, channel, body) != 3) {
        return false;
    }
    hash = strchr(body, '#');
    if (hash == NULL) {
        return false;
    }
    id_digits = (size_t)(hash - body);
    if (id_digits != 3u && id_digits != 8u) {
        return false;
    }
    f->id = (uint32_t)strtoul(body, &end, 16);
    if (end != hash) {
        return false;
    }
    f->extended = id_digits == 8u;
    f->remote = hash[1] == 'R';
    f->length = 0u;
    if (!f->remote) {
        length = parse_hex(hash + 1, f->data, sizeof f->data);
        if (length < 0) {
            return false;
        }
        f->length = (size_t)length;
    }
    return true;
}

static const struct codec_entry *find_entry(const struct frame *f)
{
    size_t i;

    if (f->extended) {
        return NULL;
    }
    for (i = 0u; i < codec_table_size; i++) {
        if (codec_table[i].frame_id == f->id) {
            return &codec_table[i];
        }
    }
    return NULL;
}

/* Python's acceptance rules of dbc/codec.py Codec.decode. */
static bool accepted(const struct codec_entry *e, const struct frame *f)
{
    if (e == NULL || f->remote || f->length != e->length) {
        return false;
    }
    if (e->e2e_protected) {
        if (!inpipe_e2e_p01_check(e->e2e_data_id, f->data, f->length)) {
            return false;
        }
        if ((f->data[1] & 0x0Fu) >= COUNTER_MODULO) {
            return false;
        }
    }
    return true;
}

/* Compares one frame with its expected line; returns true when the frame was checked
   as an accepted frame (its values and its re-packed bytes). */
static bool check_frame(const char *where, unsigned long number, const struct frame *f,
                        char *expected)
{
    char message[256];
    const struct codec_entry *e = find_entry(f);
    double values[CODEC_MAX_SIGNALS];
    uint8_t packed[MAX_PAYLOAD];
    char *token = strtok(expected, " \n");
    char *end;
    size_t k;
    int packed_length;
    bool python_accepts;

    if (token == NULL || strtoul(token, &end, 16) != f->id || *end != '\0') {
        snprintf(message, sizeof message, "frame 0x%X: expected line is for another frame",
                 (unsigned)f->id);
        fail(where, number, message);
        return false;
    }
    token = strtok(NULL, " \n");
    python_accepts = token == NULL || strcmp(token, "reject") != 0;
    if (accepted(e, f) != python_accepts) {
        snprintf(message, sizeof message, "frame 0x%X: C %s it, Python %s it",
                 (unsigned)f->id, python_accepts ? "rejects" : "accepts",
                 python_accepts ? "accepts" : "rejects");
        fail(where, number, message);
        return false;
    }
    if (!python_accepts) {
        return false;
    }
    packed_length = e->roundtrip(f->data, f->length, values, packed, sizeof packed);
    if (packed_length != (int)f->length) {
        snprintf(message, sizeof message, "%s: unpack/pack failed (%d)", e->name,
                 packed_length);
        fail(where, number, message);
        return false;
    }
    for (k = 0u; k < e->signal_count; k++) {
        double python;
        if (token == NULL) {
            snprintf(message, sizeof message, "%s: expected line has %lu values, not %lu",
                     e->name, (unsigned long)k, (unsigned long)e->signal_count);
            fail(where, number, message);
            return false;
        }
        python = strtod(token, &end);
        if (*end != '\0' || python != values[k]) {
            snprintf(message, sizeof message, "%s.%s: C %.17g, Python %s", e->name,
                     e->signals[k], values[k], token);
            fail(where, number, message);
        }
        token = strtok(NULL, " \n");
    }
    if (token != NULL) {
        snprintf(message, sizeof message, "%s: expected line has more than %lu values",
                 e->name, (unsigned long)e->signal_count);
        fail(where, number, message);
    }
    if (memcmp(packed, f->data, f->length) != 0) {
        snprintf(message, sizeof message, "%s: re-packed bytes differ", e->name);
        fail(where, number, message);
    }
    return true;
}

static unsigned long check_run(const char *log_path, const char *expected_path,
                               unsigned long *decoded, unsigned long *crcs)
{
    char line[MAX_LINE];
    char expected[MAX_LINE];
    unsigned long number = 0u;
    unsigned long frames = 0u;
    FILE *log = fopen(log_path, "r");
    FILE *exp = fopen(expected_path, "r");

    if (log == NULL || exp == NULL) {
        fprintf(stderr, "codec_test: cannot open %s\n", log == NULL ? log_path : expected_path);
        failures++;
        if (log != NULL) {
            fclose(log);
        }
        if (exp != NULL) {
            fclose(exp);
        }
        return 0u;
    }
    while (fgets(line, sizeof line, log) != NULL) {
        struct frame f;
        number++;
        if (line[0] == '\n') {
            continue;
        }
        if (!parse_candump(line, &f)) {
            fail(log_path, number, "not a candump line");
            continue;
        }
        frames++;
        if (fgets(expected, sizeof expected, exp) == NULL) {
            fail(expected_path, frames, "fewer expected lines than frames");
            break;
        }
        if (check_frame(log_path, number, &f, expected)) {
            const struct codec_entry *e = find_entry(&f);
            (*decoded)++;
            if (e != NULL && e->e2e_protected) {
                (*crcs)++;
            }
        }
    }
    if (fgets(expected, sizeof expected, exp) != NULL) {
        fail(expected_path, frames + 1u, "more expected lines than frames");
    }
    fclose(log);
    fclose(exp);
    return frames;
}

/* "DATA_ID PAYLOAD CRC" lines (hex); '#' starts a comment. Returns vectors checked. */
static unsigned long check_vectors(const char *path)
{
    char line[MAX_LINE];
    unsigned long number = 0u;
    unsigned long checked = 0u;
    FILE *in = fopen(path, "r");

    if (in == NULL) {
        fprintf(stderr, "codec_test: cannot open %s\n", path);
        failures++;
        return 0u;
    }
    while (fgets(line, sizeof line, in) != NULL) {
        unsigned data_id;
        unsigned crc;
        char hex[2u * MAX_PAYLOAD + 2u];
        uint8_t payload[MAX_PAYLOAD];
        long length;
        char message[128];

        number++;
        if (line[0] == '#' || line[0] == '\n') {
            continue;
        }
        if (sscanf(line, "%x %17s %x", &data_id, hex, &crc) != 3 || data_id > 0xFFFFu ||
            crc > 0xFFu || (length = parse_hex(hex, payload, sizeof payload)) < 2) {
            fail(path, number, "not a vector 'DATA_ID PAYLOAD CRC'");
            continue;
        }
        checked++;
        if (inpipe_e2e_p01_crc((uint16_t)data_id, payload, (size_t)length) != crc) {
            snprintf(message, sizeof message, "CRC 0x%02X, vector says 0x%02X",
                     inpipe_e2e_p01_crc((uint16_t)data_id, payload, (size_t)length), crc);
            fail(path, number, message);
        }
        payload[0] = (uint8_t)crc;
        if (!inpipe_e2e_p01_check((uint16_t)data_id, payload, (size_t)length)) {
            fail(path, number, "check rejects the vector's own CRC");
        }
    }
    fclose(in);
    return checked;
}

int main(int argc, char **argv)
{
    unsigned long decoded = 0u;
    unsigned long crcs = 0u;
    unsigned long frames;
    unsigned long vectors;

    if (argc != 4) {
        fprintf(stderr, "usage: %s RUN.log EXPECTED.txt VECTORS.txt\n", argv[0]);
        return 2;
    }
    vectors = check_vectors(argv[3]);
    frames = check_run(argv[1], argv[2], &decoded, &crcs);
    if (frames == 0u) {
        fprintf(stderr, "codec_test: no frames in %s\n", argv[1]);
        failures++;
    }
    if (vectors == 0u) {
        fprintf(stderr, "codec_test: no vectors in %s\n", argv[3]);
        failures++;
    }
    if (failures != 0u) {
        fprintf(stderr, "codec_test: FAILED, %lu mismatch(es)\n", failures);
        return 1;
    }
    printf("codec_test: %lu frames (%lu decoded as Python does and re-packed byte for "
           "byte, %lu E2E CRCs checked), %lu E2E vectors OK\n", frames, decoded, crcs,
           vectors);
    return 0;
}

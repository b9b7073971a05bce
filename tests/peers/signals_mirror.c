/* Prints the C mirror of a model's message, as hil.h lays it out, in the shape of
 * `hil contract --json` (messages.Signals, without the units) and HIL_MAX_SIGNALS: the test
 * compares the two. Offsets, sizes and types come from the compiler (offsetof, sizeof,
 * _Generic), not from a table. */
#include <stddef.h>
#include <stdio.h>

#include "hil.h"

#define TYPE(e) _Generic((e), double: "f64", uint64_t: "u64", uint32_t: "u32", default: "?")

static hil_signals s;
static int first = 1;

static void field(const char *name, size_t offset, const char *type, size_t count) {
    printf("%s{\"name\":\"%s\",\"offset\":%zu,\"type\":\"%s\",\"count\":%zu}", first ? "" : ",",
           name, offset, type, count);
    first = 0;
}

#define SCALAR(f) field(#f, offsetof(hil_signals, f), TYPE(s.f), 1)
#define ARRAY(f) field(#f, offsetof(hil_signals, f), TYPE(s.f[0]), sizeof s.f / sizeof s.f[0])

int main(void) {
    printf("{\"Signals\":{\"size\":%zu,\"align\":%zu,\"fields\":[", sizeof(hil_signals),
           _Alignof(hil_signals));
    SCALAR(seq);
    SCALAR(session);
    SCALAR(step);
    SCALAR(sim_time);
    SCALAR(publish_ns);
    SCALAR(flags);
    SCALAR(count);
    SCALAR(layout);
    SCALAR(answer_seq);
    SCALAR(answer_session);
    SCALAR(answer_publish_ns);
    SCALAR(compute_ns);
    ARRAY(values);
    printf("]},\"max_signals\":%d}\n", HIL_MAX_SIGNALS);
    return 0;
}

/* Prints the C mirror of the contract, as hil.h lays it out, in the shape of
 * `hil contract --json` (State and the flags): the test compares the two. Offsets, sizes and
 * types come from the compiler (offsetof, sizeof, _Generic), not from a table. */
#include <stddef.h>
#include <stdio.h>

#include "hil.h"

#define TYPE(e) _Generic((e), double: "f64", uint64_t: "u64", uint32_t: "u32", default: "?")

static hil_state s;
static int first = 1;

static void field(const char *name, size_t offset, const char *type, size_t count) {
    printf("%s{\"name\":\"%s\",\"offset\":%zu,\"type\":\"%s\",\"count\":%zu}", first ? "" : ",",
           name, offset, type, count);
    first = 0;
}

#define SCALAR(f) field(#f, offsetof(hil_state, f), TYPE(s.f), 1)
#define ARRAY(f) field(#f, offsetof(hil_state, f), TYPE(s.f[0]), sizeof s.f / sizeof s.f[0])

int main(void) {
    printf("{\"State\":{\"size\":%zu,\"align\":%zu,\"fields\":[", sizeof(hil_state),
           _Alignof(hil_state));
    SCALAR(seq);
    SCALAR(session);
    SCALAR(step);
    SCALAR(sim_time);
    SCALAR(publish_ns);
    SCALAR(flags);
    SCALAR(_reserved);
    ARRAY(x);
    ARRAY(omega);
    printf("]},\"flags\":{\"REQUEST\":%u,\"END_OF_RUN\":%u,\"FAILSAFE\":%u,\"LOCKSTEP\":%u,"
           "\"DIVERGED\":%u,\"INVALID\":%u,\"SATURATED\":%u,\"STALE_INPUT\":%u}}\n",
           HIL_REQUEST, HIL_END_OF_RUN, HIL_FAILSAFE, HIL_LOCKSTEP, HIL_DIVERGED, HIL_INVALID,
           HIL_SATURATED, HIL_STALE_INPUT);
    return 0;
}

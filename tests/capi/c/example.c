/* docs/c-api.md's worked example: where is the base_link in the map, now and over a sweep? */
#include <shmtf.h>
#include <stdio.h>

int main(int argc, char **argv) {
    shmtf_reader *tf;
    /* NULL: the default segment ($SHMTF_SEGMENT, else /shmtf_domain_<ROS_DOMAIN_ID>) */
    if (shmtf_attach(argc > 1 ? argv[1] : NULL, &tf) != SHMTF_OK) {
        fprintf(stderr, "attach: %s\n", shmtf_last_error());
        return 1;
    }

    /* tf2's lookupTransform("map", "base_link", time 0 = the latest common time) */
    shmtf_transform t;
    int rc = shmtf_lookup_transform(tf, "map", "base_link", 0, &t);
    if (rc != SHMTF_OK) {
        /* e.g. ExtrapolationException: Lookup would require extrapolation ... */
        fprintf(stderr, "%s: %s\n", shmtf_exception_name(rc), shmtf_last_error());
        shmtf_detach(tf);
        return 1;
    }
    char when[SHMTF_TIME_TEXT_SIZE];
    shmtf_format_time(t.stamp_ns, when);
    printf("at %s base_link is at (%.3f, %.3f, %.3f) in map\n", when, t.translation[0],
           t.translation[1], t.translation[2]);

    /* a batch: the same pair at 4 stamps ending at t.stamp_ns, 10 ms apart */
    int64_t stamps[4];
    double translations[4][3], rotations[4][4];
    for (int i = 0; i < 4; i++) stamps[i] = t.stamp_ns - (3 - i) * 10000000LL;
    rc = shmtf_lookup_many(tf, "map", "base_link", stamps, 4, &translations[0][0], &rotations[0][0]);
    if (rc == SHMTF_OK) {
        for (int i = 0; i < 4; i++) printf("  x(%d) = %.3f\n", i, translations[i][0]);
    } else {
        fprintf(stderr, "%s\n", shmtf_last_error());
    }

    /* canTransform never raises: the status, and tf2's error string */
    if (shmtf_can_transform(tf, "map", "no_such_frame", 0) != SHMTF_OK)
        printf("cannot: %s\n", shmtf_last_error());

    shmtf_detach(tf);
    return 0;
}

/*
 * probe: answers lookups through the public C API (shmtf.h), one command per line on stdin,
 * fields separated by tabs, for tests that hold C's answers to Python's bit for bit.
 *
 *   attach NAME                         -> ok | err ...
 *   lookup TARGET SOURCE TIME           -> ok STAMP TX TY TZ QX QY QZ QW (hex floats) | err ...
 *   full TARGET TTIME SOURCE STIME FIXED -> as lookup
 *   can TARGET SOURCE TIME              -> ok | err ...
 *   wait TARGET SOURCE TIME TIMEOUT_NS  -> as can, after waiting up to TIMEOUT_NS for it
 *   many TARGET SOURCE N T1 .. TN       -> ok then N lines "TX .. QW" | err ...
 *   points TARGET SOURCE N T1..TN X1 Y1 Z1 .. (hex floats) -> ok then N lines "X Y Z" | err ...
 *   yaml | string                       -> ok LENGTH then the text's bytes and a newline
 *   frames                              -> ok N then per frame NAME PARENT KIND COUNT NEWEST OLDEST AUTH
 *   status                              -> ok STATE_NAME PID FRAME_COUNT
 *   time NS                             -> ok TEXT
 * An error line is "err STATUS_NAME EXCEPTION_OR_- MESSAGE" with \\ and newlines escaped.
 */
#include <shmtf.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static shmtf_reader *rd;

static void put_escaped(const char *s) {
    for (; *s; s++) {
        if (*s == '\\') fputs("\\\\", stdout);
        else if (*s == '\n') fputs("\\n", stdout);
        else if (*s == '\t') fputs("\\t", stdout);
        else putchar(*s);
    }
}

static void err(int rc) {
    const char *exc = shmtf_exception_name(rc);
    printf("err\t%s\t%s\t", shmtf_status_name(rc), exc ? exc : "-");
    put_escaped(shmtf_last_error());
    putchar('\n');
}

static void put_tf(const shmtf_transform *t) {
    printf("ok\t%lld", (long long)t->stamp_ns);
    for (int i = 0; i < 3; i++) printf("\t%a", t->translation[i]);
    for (int i = 0; i < 4; i++) printf("\t%a", t->rotation[i]);
    putchar('\n');
}

static char *field(char **p) {
    char *s = *p;
    if (!s) return (char *)"";
    char *tab = strchr(s, '\t');
    if (tab) {
        *tab = '\0';
        *p = tab + 1;
    } else {
        *p = NULL;
    }
    return s;
}

int main(void) {
    static char line[1 << 22];
    while (fgets(line, sizeof line, stdin)) {
        size_t n = strlen(line);
        if (n && line[n - 1] == '\n') line[--n] = '\0';
        char *p = line;
        char *cmd = field(&p);
        int rc;
        if (strcmp(cmd, "attach") == 0) {
            shmtf_detach(rd);
            rd = NULL;
            rc = shmtf_attach(field(&p), &rd);
            if (rc) err(rc); else puts("ok");
        } else if (strcmp(cmd, "lookup") == 0) {
            char *t = field(&p), *s = field(&p);
            long long time = strtoll(field(&p), NULL, 10);
            shmtf_transform tf;
            rc = shmtf_lookup_transform(rd, t, s, time, &tf);
            if (rc) err(rc); else put_tf(&tf);
        } else if (strcmp(cmd, "full") == 0) {
            char *t = field(&p);
            long long tt = strtoll(field(&p), NULL, 10);
            char *s = field(&p);
            long long st = strtoll(field(&p), NULL, 10);
            char *f = field(&p);
            shmtf_transform tf;
            rc = shmtf_lookup_transform_full(rd, t, tt, s, st, f, &tf);
            if (rc) err(rc); else put_tf(&tf);
        } else if (strcmp(cmd, "can") == 0) {
            char *t = field(&p), *s = field(&p);
            long long time = strtoll(field(&p), NULL, 10);
            rc = shmtf_can_transform(rd, t, s, time);
            if (rc) err(rc); else puts("ok");
        } else if (strcmp(cmd, "wait") == 0) {
            char *t = field(&p), *s = field(&p);
            long long time = strtoll(field(&p), NULL, 10);
            long long timeout_ns = strtoll(field(&p), NULL, 10);
            rc = shmtf_wait_for_transform(rd, t, s, time, timeout_ns);
            if (rc) err(rc); else puts("ok");
        } else if (strcmp(cmd, "many") == 0 || strcmp(cmd, "points") == 0) {
            int pts = cmd[0] == 'p';
            char *t = field(&p), *s = field(&p);
            size_t k = strtoull(field(&p), NULL, 10);
            int64_t *st = malloc(sizeof *st * (k + 1));
            double *a = malloc(sizeof(double) * 3 * (k + 1)), *b = malloc(sizeof(double) * 4 * (k + 1));
            for (size_t i = 0; i < k; i++) st[i] = strtoll(field(&p), NULL, 10);
            if (pts)
                for (size_t i = 0; i < 3 * k; i++) a[i] = strtod(field(&p), NULL);
            rc = pts ? shmtf_transform_points(rd, t, s, st, k, a, k, b) : shmtf_lookup_many(rd, t, s, st, k, a, b);
            if (rc) {
                err(rc);
            } else {
                puts("ok");
                for (size_t i = 0; i < k; i++) {
                    if (pts) {
                        printf("%a\t%a\t%a\n", b[3 * i], b[3 * i + 1], b[3 * i + 2]);
                    } else {
                        printf("%a\t%a\t%a", a[3 * i], a[3 * i + 1], a[3 * i + 2]);
                        printf("\t%a\t%a\t%a\t%a\n", b[4 * i], b[4 * i + 1], b[4 * i + 2], b[4 * i + 3]);
                    }
                }
            }
            free(st);
            free(a);
            free(b);
        } else if (strcmp(cmd, "yaml") == 0 || strcmp(cmd, "string") == 0) {
            char *text;
            rc = cmd[0] == 'y' ? shmtf_all_frames_as_yaml(rd, &text) : shmtf_all_frames_as_string(rd, &text);
            if (rc) {
                err(rc);
            } else {
                printf("ok\t%zu\n%s\n", strlen(text), text);
                shmtf_free(text);
            }
        } else if (strcmp(cmd, "frames") == 0) {
            size_t count;
            rc = shmtf_frames(rd, NULL, 0, &count);
            shmtf_frame_info *fi = calloc(count + 1, sizeof *fi);
            if (!rc) rc = shmtf_frames(rd, fi, count, &count);
            if (rc) {
                err(rc);
            } else {
                printf("ok\t%zu\n", count);
                for (size_t i = 0; i < count; i++)
                    printf("%s\t%s\t%d\t%u\t%lld\t%lld\t%s\n", fi[i].name, fi[i].parent ? fi[i].parent : "-",
                           fi[i].kind, fi[i].count, (long long)fi[i].newest_ns, (long long)fi[i].oldest_ns,
                           fi[i].authority);
            }
            free(fi);
        } else if (strcmp(cmd, "status") == 0) {
            shmtf_writer_status ws;
            rc = shmtf_get_writer_status(rd, &ws);
            if (rc) err(rc); else printf("ok\t%s\t%u\t%u\n", shmtf_writer_state_name(ws.state), ws.pid, ws.frame_count);
        } else if (strcmp(cmd, "time") == 0) {
            char buf[SHMTF_TIME_TEXT_SIZE];
            shmtf_format_time(strtoll(field(&p), NULL, 10), buf);
            printf("ok\t%s\n", buf);
        } else {
            printf("err\tE_USAGE\t-\tunknown command\n");
        }
        fflush(stdout);
    }
    shmtf_detach(rd);
    return 0;
}

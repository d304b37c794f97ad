/*
 * The file-trust check (trust.h): one rule for the Python binding (py_trust.c) and the C API's
 * attach (api.c), so that shmtf.Buffer and shmtf_attach refuse the same files with the same
 * words.
 */
#define _GNU_SOURCE
#include "trust.h"

#include <ctype.h>
#include <errno.h>
#include <fcntl.h>
#include <pwd.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

/* The uid the kernel shows for an owner not mapped into this user namespace; none (-1) in the
 * initial user namespace, where every uid is mapped. */
static unsigned overflow_uid(void) {
    FILE *m = fopen("/proc/self/uid_map", "re");
    if (m) {
        unsigned inside, outside, count;
        int initial = fscanf(m, "%u %u %u", &inside, &outside, &count) == 3 && inside == 0 && outside == 0 &&
                      count == 4294967295u;
        fclose(m);
        if (initial) return (unsigned)-1;
    }
    unsigned uid = 65534;
    FILE *f = fopen("/proc/sys/kernel/overflowuid", "re");
    if (f) {
        if (fscanf(f, "%u", &uid) != 1) uid = 65534;
        fclose(f);
    }
    return uid;
}

void trust_describe_uid(unsigned uid, char *buf, size_t size) {
    struct passwd pw, *found = NULL;
    char tmp[1024];
    const char *user = getpwuid_r((uid_t)uid, &pw, tmp, sizeof tmp, &found) == 0 && found ? pw.pw_name : NULL;
    const char *unmapped = uid == overflow_uid() ? "not mapped into this user namespace" : NULL;
    if (user && unmapped)
        snprintf(buf, size, "uid %u (%s: %s)", uid, user, unmapped);
    else if (user || unmapped)
        snprintf(buf, size, "uid %u (%s)", uid, user ? user : unmapped);
    else
        snprintf(buf, size, "uid %u", uid);
}

/* SHMTF_WRITER_USER as a uid: 1 and *uid when set and valid, 0 when unset, -1 (with why) when it
 * names nobody. */
static int writer_user(unsigned *uid, char *why, size_t why_size) {
    const char *v = getenv(SHMTF_WRITER_USER_ENV);
    if (!v) return 0;
    char text[256];
    while (isspace((unsigned char)*v)) v++;
    size_t n = strlen(v);
    while (n && isspace((unsigned char)v[n - 1])) n--;
    if (n == 0) return 0;
    if (n >= sizeof text) n = sizeof text - 1;
    memcpy(text, v, n);
    text[n] = '\0';
    char *end = NULL;
    errno = 0;
    unsigned long u = strtoul(text, &end, 10);
    if (isdigit((unsigned char)text[0]) && *end == '\0' && errno == 0 && u <= 0xfffffffeUL) {
        *uid = (unsigned)u;
        return 1;
    }
    struct passwd pw, *found = NULL;
    char tmp[1024];
    if (getpwnam_r(text, &pw, tmp, sizeof tmp, &found) == 0 && found) {
        *uid = (unsigned)pw.pw_uid;
        return 1;
    }
    snprintf(why, why_size, "%s='%s' is neither a uid nor a user of this system", SHMTF_WRITER_USER_ENV, text);
    return -1;
}

static const char *type_name(mode_t m) {
    if (S_ISDIR(m)) return "a directory";
    if (S_ISFIFO(m)) return "a FIFO";
    if (S_ISLNK(m)) return "a symbolic link";
    if (S_ISSOCK(m)) return "a socket";
    if (S_ISCHR(m)) return "a character device";
    if (S_ISBLK(m)) return "a block device";
    return "not a regular file";
}

static const char *bare(const char *name) {
    while (*name == '/') name++;
    return name;
}

int trust_check(const char *name, const struct stat *st, trust_owners_t owners, char *why, size_t why_size) {
    name = bare(name);
    char owner[256];
    if (!S_ISREG(st->st_mode)) {
        trust_describe_uid((unsigned)st->st_uid, owner, sizeof owner);
        snprintf(why, why_size,
                 "refusing %s/%s: it is %s, not a regular file (owner %s; no shmtf writer makes one)",
                 SHMTF_SHM_DIR, name, type_name(st->st_mode), owner);
        return TRUST_REFUSED;
    }
    unsigned me = (unsigned)geteuid(), uid = (unsigned)st->st_uid;
    int trusted;
    const char *expected;
    char expect_buf[400];
    if (owners == TRUST_WRITER_ACCOUNT) {
        unsigned named = 0;
        int has = writer_user(&named, why, why_size);
        if (has < 0) return TRUST_REFUSED;
        trusted = uid == 0 || uid == me || (has && uid == named);
        if (has) {
            char who[256];
            trust_describe_uid(named, who, sizeof who);
            snprintf(expect_buf, sizeof expect_buf, "root, this process's uid %u, or %s=%s", me,
                     SHMTF_WRITER_USER_ENV, who);
        } else {
            snprintf(expect_buf, sizeof expect_buf,
                     "root or this process's uid %u; set %s to the writer's uid or user to trust another", me,
                     SHMTF_WRITER_USER_ENV);
        }
        expected = expect_buf;
    } else {
        trusted = uid == me;
        snprintf(expect_buf, sizeof expect_buf, "this writer's uid %u: it leaves other accounts' files alone", me);
        expected = expect_buf;
    }
    if (!trusted) {
        trust_describe_uid(uid, owner, sizeof owner);
        snprintf(why, why_size, "refusing %s/%s: it is owned by %s, not by the writer's account (%s)", SHMTF_SHM_DIR,
                 name, owner, expected);
        return TRUST_REFUSED;
    }
    mode_t open_to = owners == TRUST_OWN_PRIVATE ? (S_IRWXG | S_IRWXO) : (S_IWGRP | S_IWOTH);
    if (st->st_mode & open_to) {
        trust_describe_uid(uid, owner, sizeof owner);
        snprintf(why, why_size, "refusing %s/%s: its mode %04o lets %s %s it (owner %s)", SHMTF_SHM_DIR, name,
                 (unsigned)(st->st_mode & 07777), (st->st_mode & open_to & (S_IRWXO)) ? "others" : "its group",
                 owners == TRUST_OWN_PRIVATE ? "open" : "write", owner);
        return TRUST_REFUSED;
    }
    return TRUST_OK;
}

int trust_open(const char *name, int writable, trust_owners_t owners, int *fd_out, struct stat *st, char *why,
               size_t why_size, int *err) {
    *fd_out = -1;
    *err = 0;
    char path[512];
    int n = snprintf(path, sizeof path, "%s/%s", SHMTF_SHM_DIR, bare(name));
    if (n < 0 || (size_t)n >= sizeof path) {
        *err = ENAMETOOLONG;
        snprintf(why, why_size, "segment name too long: '%s'", name);
        return TRUST_SYSTEM;
    }
    int flags = (writable ? O_RDWR : O_RDONLY) | O_NONBLOCK | O_NOFOLLOW | O_CLOEXEC | O_NOCTTY;
    int fd = open(path, flags);
    if (fd < 0) {
        int e = errno;
        *err = e;
        if (e == ENOENT) {
            snprintf(why, why_size, "%s does not exist", path);
            return TRUST_ABSENT;
        }
        struct stat ls;
        if (fstatat(AT_FDCWD, path, &ls, AT_SYMLINK_NOFOLLOW) == 0 && !S_ISREG(ls.st_mode)) {
            *err = 0;
            return trust_check(name, &ls, owners, why, why_size);
        }
        if (fstatat(AT_FDCWD, path, &ls, AT_SYMLINK_NOFOLLOW) == 0) {
            char owner[256];
            trust_describe_uid((unsigned)ls.st_uid, owner, sizeof owner);
            snprintf(why, why_size, "cannot open %s (owned by %s, mode %04o) %s: %s", path, owner,
                     (unsigned)(ls.st_mode & 07777), writable ? "for writing" : "for reading", strerror(e));
        } else {
            snprintf(why, why_size, "cannot open %s: %s", path, strerror(e));
        }
        return TRUST_SYSTEM;
    }
    if (fstat(fd, st) < 0) {
        int e = errno;
        close(fd);
        *err = e;
        snprintf(why, why_size, "cannot stat %s: %s", path, strerror(e));
        return TRUST_SYSTEM;
    }
    int rc = trust_check(name, st, owners, why, why_size);
    if (rc != TRUST_OK) {
        close(fd);
        return rc;
    }
    *fd_out = fd;
    return TRUST_OK;
}

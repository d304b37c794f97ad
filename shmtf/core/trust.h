/*
 * Opening a segment file without trusting the name: the file-trust check readers and the writer
 * run on every open of /dev/shm/<name> (docs/format.md, "Trust model").
 *
 * The open never blocks (O_NONBLOCK: a FIFO planted at the name cannot hang the caller), never
 * follows a symbolic link (O_NOFOLLOW), and the descriptor is then checked with fstat: a
 * regular file, owned by an account the caller trusts, writable by nobody else.
 */
#ifndef SHMTF_TRUST_H
#define SHMTF_TRUST_H

#include <stddef.h>
#include <sys/stat.h>

/* Where Linux (glibc's shm_open) keeps POSIX shared-memory objects. */
#define SHMTF_SHM_DIR "/dev/shm"

/* The variable naming the writer's account for readers (a uid or a user name). */
#define SHMTF_WRITER_USER_ENV "SHMTF_WRITER_USER"

typedef enum {
    TRUST_OK = 0,
    TRUST_ABSENT = 1,  /* no file of that name */
    TRUST_REFUSED = 2, /* a file, but not one to trust: `why` says whose, what mode or what type */
    TRUST_SYSTEM = 3,  /* open or fstat failed otherwise: `why` and errno say how */
} trust_status_t;

/* Whose files a caller accepts. */
typedef enum {
    TRUST_WRITER_ACCOUNT = 0, /* a reader: root, the caller's own uid, or SHMTF_WRITER_USER */
    TRUST_OWN_ACCOUNT = 1,    /* the writer: its own effective uid only */
    TRUST_OWN_PRIVATE = 2,    /* the writer's lock file: its own uid, no access for anyone else */
} trust_owners_t;

/* Open SHMTF_SHM_DIR/<name> (name with or without its leading '/') read-only, or read-write
 * when `writable`, and check it. On TRUST_OK *fd_out is an O_CLOEXEC descriptor and *st its
 * fstat; otherwise nothing stays open, `why` holds a sentence naming the segment and *err the
 * errno (0 for a refusal). */
int trust_open(const char *name, int writable, trust_owners_t owners, int *fd_out, struct stat *st, char *why,
               size_t why_size, int *err);

/* Check a descriptor already open (the same rules as trust_open); TRUST_OK or TRUST_REFUSED. */
int trust_check(const char *name, const struct stat *st, trust_owners_t owners, char *why, size_t why_size);

/* "uid 1000 (alice)", "uid 65534 (nobody: not mapped in this user namespace)", into buf. */
void trust_describe_uid(unsigned uid, char *buf, size_t size);

#endif

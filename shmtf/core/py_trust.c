/*
 * shmtf._core's trust functions (trust.h for the rule): shmtf.segment opens every segment, lock
 * and temporary file through them, so Python and the C API refuse the same files alike.
 */
#include "py_trust.h"

#include <errno.h>
#include <unistd.h>

#include "trust.h"

/* SegmentUntrustedError(text), fetched from shmtf.errors when needed (a refusal is rare). */
static PyObject *raise_untrusted(const char *why) {
    PyObject *errors = PyImport_ImportModule("shmtf.errors");
    if (!errors) return NULL;
    PyObject *cls = PyObject_GetAttrString(errors, "SegmentUntrustedError");
    Py_DECREF(errors);
    if (!cls) return NULL;
    PyErr_SetString(cls, why);
    Py_DECREF(cls);
    return NULL;
}

static int owners_arg(int owners) {
    if (owners != TRUST_WRITER_ACCOUNT && owners != TRUST_OWN_ACCOUNT && owners != TRUST_OWN_PRIVATE) {
        PyErr_Format(PyExc_ValueError, "owners must be one of the TRUST_* constants, not %d", owners);
        return -1;
    }
    return 0;
}

static PyObject *py_trust_open(PyObject *self, PyObject *args, PyObject *kw) {
    (void)self;
    static char *kwlist[] = {"name", "writable", "owners", NULL};
    const char *name;
    int writable = 0, owners = TRUST_WRITER_ACCOUNT;
    if (!PyArg_ParseTupleAndKeywords(args, kw, "s|pi", kwlist, &name, &writable, &owners)) return NULL;
    if (owners_arg(owners) < 0) return NULL;
    int fd, err, rc;
    struct stat st;
    char why[1024];
    Py_BEGIN_ALLOW_THREADS
    rc = trust_open(name, writable, (trust_owners_t)owners, &fd, &st, why, sizeof why, &err);
    Py_END_ALLOW_THREADS
    switch (rc) {
    case TRUST_OK:
        return Py_BuildValue("(iLKKI)", fd, (long long)st.st_size, (unsigned long long)st.st_ino,
                             (unsigned long long)st.st_dev, (unsigned)st.st_uid);
    case TRUST_ABSENT: {
        PyObject *e = Py_BuildValue("(is)", ENOENT, why);
        if (e) PyErr_SetObject(PyExc_FileNotFoundError, e);
        Py_XDECREF(e);
        return NULL;
    }
    case TRUST_REFUSED: return raise_untrusted(why);
    default: {
        PyObject *e = Py_BuildValue("(is)", err ? err : EIO, why);
        if (e) PyErr_SetObject(PyExc_OSError, e);
        Py_XDECREF(e);
        return NULL;
    }
    }
}

static PyObject *py_trust_refusal(PyObject *self, PyObject *args) {
    (void)self;
    const char *name;
    unsigned mode, uid;
    int owners;
    if (!PyArg_ParseTuple(args, "sIIi", &name, &mode, &uid, &owners)) return NULL;
    if (owners_arg(owners) < 0) return NULL;
    struct stat st = {0};
    st.st_mode = (mode_t)mode;
    st.st_uid = (uid_t)uid;
    char why[1024];
    if (trust_check(name, &st, (trust_owners_t)owners, why, sizeof why) == TRUST_OK) Py_RETURN_NONE;
    return PyUnicode_FromString(why);
}

static PyObject *py_describe_uid(PyObject *self, PyObject *arg) {
    (void)self;
    unsigned long uid = PyLong_AsUnsignedLong(arg);
    if (uid == (unsigned long)-1 && PyErr_Occurred()) return NULL;
    char buf[512];
    trust_describe_uid((unsigned)uid, buf, sizeof buf);
    return PyUnicode_FromString(buf);
}

static PyMethodDef trust_methods[] = {
    {"trust_open", (PyCFunction)(void (*)(void))py_trust_open, METH_VARARGS | METH_KEYWORDS,
     "trust_open(name, writable=False, owners=TRUST_WRITER_ACCOUNT) -> (fd, size, ino, dev, uid).\n"
     "Open SHM_DIR/name without blocking or following a link, and check it is a regular file of a\n"
     "trusted owner that nobody else can write. Raises FileNotFoundError (absent),\n"
     "SegmentUntrustedError (refused: says whose, what mode or what type) or OSError."},
    {"trust_refusal", py_trust_refusal, METH_VARARGS,
     "trust_refusal(name, st_mode, st_uid, owners) -> None if trusted, else the refusal's text"},
    {"describe_uid", py_describe_uid, METH_O, "describe_uid(uid) -> 'uid 1000 (alice)'"},
    {NULL, NULL, 0, NULL}};

int py_trust_init(PyObject *m) {
    if (PyModule_AddFunctions(m, trust_methods) < 0) return -1;
    if (PyModule_AddStringConstant(m, "SHM_DIR", SHMTF_SHM_DIR) < 0) return -1;
    if (PyModule_AddStringConstant(m, "WRITER_USER_ENV", SHMTF_WRITER_USER_ENV) < 0) return -1;
    if (PyModule_AddIntConstant(m, "TRUST_WRITER_ACCOUNT", TRUST_WRITER_ACCOUNT) < 0) return -1;
    if (PyModule_AddIntConstant(m, "TRUST_OWN_ACCOUNT", TRUST_OWN_ACCOUNT) < 0) return -1;
    if (PyModule_AddIntConstant(m, "TRUST_OWN_PRIVATE", TRUST_OWN_PRIVATE) < 0) return -1;
    return 0;
}

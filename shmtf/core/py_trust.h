/*
 * The Python face of the file-trust check (trust.h) in shmtf._core: py_trust_init adds the
 * functions and constants to the module.
 */
#ifndef SHMTF_PY_TRUST_H
#define SHMTF_PY_TRUST_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>

/* Add trust_open, trust_refusal, describe_uid and SHM_DIR, TRUST_* to module m; -1 on error. */
int py_trust_init(PyObject *m);

#endif

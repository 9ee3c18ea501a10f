/* The lockstep's two per-step MAVLink 2 frames, packed and read in C (twin/io/mavlink/step_codec.py).
 *
 * A second copy of what twin/io/mavlink/protocol.py and frames.py do in Python for the command
 * (SET_ACTUATOR_CONTROL_TARGET) and the measurement (DEBUG_FLOAT_ARRAY "AERO_MEAS"), for the one
 * case a lockstep step takes: an unsigned frame whose every field is in range. Anything else
 * (a signed link, a value beyond float32, a NaN voltage, a frame that is not exactly one such
 * message, a command the vehicle must refuse) returns None, and the caller takes the Python path,
 * which then does what it always did. tests/test_step_codec.py checks the frames byte for byte
 * against the Python path and pymavlink, and the reads value for value.
 *
 * The protocol's numbers (message ids, CRC_EXTRA bytes, the array's name, flag bits, payload sizes,
 * the largest remainder) are not written here: step_codec.py hands them in once with configure(),
 * from pymavlink's dialect and protocol.py. What is written here is MAVLink 2's frame layout
 * (10-byte header, payload with trailing zeros trimmed, CRC-16/MCRF4XX over header and payload and
 * the CRC_EXTRA byte), which the MAVLink specification fixes.
 *
 * Floating point: no -ffast-math and -ffp-contract=off (step_codec.py's flags), so each conversion
 * and sum rounds as the Python code's does (a double to float32: round to nearest; hi + lo in double).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

#if !defined(__BYTE_ORDER__) || __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
#error "step_codec.c writes MAVLink's little-endian fields with memcpy: a little-endian machine only"
#endif

#define STX_V2 0xFD
#define HEADER_LEN 10
#define CRC_LEN 2
#define MEAS_N 16               /* doubles in AERO_MEAS: protocol.MEAS_LAYOUT, checked by configure() */
#define MEAS_HEAD 20            /* time_usec u64, array_id u16, name char[10] */
#define MEAS_LEN (MEAS_HEAD + 2 * MEAS_N * 4)
#define CMD_LEN 43              /* time_usec u64, controls float[8], group_mlx, target_system, target_component */

static int configured = 0;
static uint32_t cmd_id, meas_id;
static uint8_t cmd_extra, meas_extra;
static Py_ssize_t cmd_size, meas_size;      /* the messages' full payload sizes (a longer payload is refused) */
static char meas_name[10];
static long flag_state, flag_accel, flag_dist;
static double max_remainder;

static uint16_t crc16(const uint8_t *p, Py_ssize_t n, uint16_t crc)
{
    /* CRC-16/MCRF4XX (X.25), MAVLink's checksum */
    for (Py_ssize_t i = 0; i < n; i++) {
        uint8_t t = p[i] ^ (uint8_t)(crc & 0xFF);
        t ^= (uint8_t)(t << 4);
        crc = (uint16_t)((crc >> 8) ^ ((uint16_t)t << 8) ^ ((uint16_t)t << 3) ^ (t >> 4));
    }
    return crc;
}

/* 1 when seq and the ids fit their header bytes (else the Python path's struct.pack raises, and says so). */
static int header_ok(long seq, long sysid, long compid)
{
    return seq >= 0 && seq <= 255 && sysid >= 0 && sysid <= 255 && compid >= 0 && compid <= 255;
}

/* A frame of ``payload`` (trailing zeros trimmed, at least one byte kept) as bytes. */
static PyObject *frame(const uint8_t *payload, Py_ssize_t len, long seq, long sysid, long compid, uint32_t msgid,
                       uint8_t extra)
{
    while (len > 1 && payload[len - 1] == 0)
        len--;
    PyObject *out = PyBytes_FromStringAndSize(NULL, HEADER_LEN + len + CRC_LEN);
    if (out == NULL)
        return NULL;
    uint8_t *f = (uint8_t *)PyBytes_AS_STRING(out);
    f[0] = STX_V2;
    f[1] = (uint8_t)len;
    f[2] = 0;
    f[3] = 0;
    f[4] = (uint8_t)seq;
    f[5] = (uint8_t)sysid;
    f[6] = (uint8_t)compid;
    f[7] = (uint8_t)(msgid & 0xFF);
    f[8] = (uint8_t)((msgid >> 8) & 0xFF);
    f[9] = (uint8_t)(msgid >> 16);
    memcpy(f + HEADER_LEN, payload, (size_t)len);
    uint16_t crc = crc16(f + 1, HEADER_LEN - 1 + len, 0xFFFF);
    crc = crc16(&extra, 1, crc);
    f[HEADER_LEN + len] = (uint8_t)(crc & 0xFF);
    f[HEADER_LEN + len + 1] = (uint8_t)(crc >> 8);
    return out;
}

/* The payload of ``buf`` if it is exactly one unsigned MAVLink 2 frame of ``msgid`` with a right
 * checksum (frames.lone_payload), zero-extended into ``out`` (``size`` bytes); else 0. */
static int lone_payload(const uint8_t *d, Py_ssize_t n, uint32_t msgid, uint8_t extra, Py_ssize_t size, uint8_t *out,
                        Py_ssize_t out_len)
{
    if (n < HEADER_LEN + CRC_LEN || d[0] != STX_V2 || d[2] != 0 || n != HEADER_LEN + CRC_LEN + d[1])
        return 0;
    if (((uint32_t)d[7] | ((uint32_t)d[8] << 8) | ((uint32_t)d[9] << 16)) != msgid)
        return 0;
    Py_ssize_t len = d[1];
    uint16_t crc = crc16(d + 1, HEADER_LEN - 1 + len, 0xFFFF);
    crc = crc16(&extra, 1, crc);
    if ((d[n - 2] | (d[n - 1] << 8)) != crc || len > size)
        return 0;
    memset(out, 0, (size_t)out_len);
    memcpy(out, d + HEADER_LEN, (size_t)(len < out_len ? len : out_len));
    return 1;
}

/* lone_payload of the bytes-like ``o``, with the frame's source ids in ``*sysid``, ``*compid``: 1 if it is
 * one, 0 if not, -1 (an exception set) if ``o`` has no buffer. */
static int lone_of(PyObject *o, uint32_t msgid, uint8_t extra, Py_ssize_t size, uint8_t *out, Py_ssize_t out_len,
                   int *sysid, int *compid)
{
    Py_buffer in;
    if (PyObject_GetBuffer(o, &in, PyBUF_SIMPLE) < 0)
        return -1;
    const uint8_t *d = (const uint8_t *)in.buf;
    int ok = lone_payload(d, in.len, msgid, extra, size, out, out_len);
    *sysid = ok ? d[5] : -1;
    *compid = ok ? d[6] : -1;
    PyBuffer_Release(&in);
    return ok;
}

/* ``n`` doubles from ``o`` (a C-contiguous float64 buffer of exactly n, e.g. an ndarray) into ``out``;
 * None gives NaN and 0 is returned in ``*present``. -1 (no exception set) when ``o`` is anything else. */
static int doubles(PyObject *o, double *out, Py_ssize_t n, int *present)
{
    if (o == Py_None) {
        for (Py_ssize_t i = 0; i < n; i++)
            out[i] = NAN;
        *present = 0;
        return 0;
    }
    Py_buffer v;
    if (PyObject_GetBuffer(o, &v, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) {
        PyErr_Clear();
        return -1;
    }
    int ok = v.itemsize == 8 && v.len == n * 8 && v.format != NULL &&
             (strcmp(v.format, "d") == 0 || strcmp(v.format, "<d") == 0 || strcmp(v.format, "=d") == 0);
    if (ok)
        memcpy(out, v.buf, (size_t)(n * 8));
    PyBuffer_Release(&v);
    *present = 1;
    return ok ? 0 : -1;
}

/* 1 when configure() has run and ``name`` got ``want`` arguments; else 0 with the exception set. */
static int ready(const char *name, Py_ssize_t nargs, Py_ssize_t want)
{
    if (!configured) {
        PyErr_SetString(PyExc_RuntimeError, "step_codec: configure() was not called");
        return 0;
    }
    if (nargs != want) {
        PyErr_Format(PyExc_TypeError, "%s takes %zd arguments", name, want);
        return 0;
    }
    return 1;
}

/* configure(cmd_id, cmd_extra, cmd_size, meas_id, meas_extra, meas_size, meas_name, meas_n,
 *           flag_state, flag_accel, flag_dist, max_remainder) */
static PyObject *py_configure(PyObject *self, PyObject *args)
{
    unsigned int ci, mi, ce, me;
    Py_ssize_t cs, ms, mn, name_len;
    const char *name;
    long fs, fa, fd;
    double mr;
    if (!PyArg_ParseTuple(args, "IInIInz#nllld", &ci, &ce, &cs, &mi, &me, &ms, &name, &name_len, &mn, &fs, &fa, &fd,
                          &mr))
        return NULL;
    if (mn != MEAS_N || name_len > 10 || cs < CMD_LEN || ms < MEAS_LEN || ce > 255 || me > 255) {
        PyErr_SetString(PyExc_ValueError, "step_codec: the protocol does not fit this codec's layout");
        return NULL;
    }
    cmd_id = ci;
    cmd_extra = (uint8_t)ce;
    cmd_size = cs;
    meas_id = mi;
    meas_extra = (uint8_t)me;
    meas_size = ms;
    memset(meas_name, 0, sizeof meas_name);
    memcpy(meas_name, name, (size_t)name_len);
    flag_state = fs;
    flag_accel = fa;
    flag_dist = fd;
    max_remainder = mr;
    configured = 1;
    Py_RETURN_NONE;
}

/* pack_measurement(seq, sysid, compid, time_usec, step, flags, angles, rates, state, volts, accel, dist)
 * -> the AERO_MEAS frame (protocol.measurement_message packed), or None (take the Python path). */
static PyObject *py_pack_measurement(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (!ready("pack_measurement", nargs, 12))
        return NULL;
    long seq = PyLong_AsLong(args[0]), sysid = PyLong_AsLong(args[1]), compid = PyLong_AsLong(args[2]);
    unsigned long long time_usec = PyLong_AsUnsignedLongLong(args[3]);
    long long step = PyLong_AsLongLong(args[4]);
    long flags = PyLong_AsLong(args[5]);
    if (PyErr_Occurred()) {
        PyErr_Clear();
        Py_RETURN_NONE;
    }
    if (!header_ok(seq, sysid, compid))
        Py_RETURN_NONE;
    double v[MEAS_N];
    int has_state, has_accel, has_dist, present;
    v[0] = (double)step;
    if (doubles(args[6], v + 1, 2, &present) < 0 || !present || doubles(args[7], v + 3, 2, &present) < 0 || !present ||
        doubles(args[8], v + 5, 4, &has_state) < 0 || doubles(args[9], v + 9, 2, &present) < 0 ||
        doubles(args[10], v + 11, 2, &has_accel) < 0 || doubles(args[11], v + 13, 2, &has_dist) < 0)
        Py_RETURN_NONE;
    v[15] = (double)(flags | (has_state ? flag_state : 0) | (has_accel ? flag_accel : 0) | (has_dist ? flag_dist : 0));
    uint8_t payload[MEAS_LEN];
    uint16_t array_id = (uint16_t)(step & 0xFFFF);
    memcpy(payload, &time_usec, 8);
    memcpy(payload + 8, &array_id, 2);
    memcpy(payload + 10, meas_name, 10);
    for (int i = 0; i < MEAS_N; i++) {
        float hi = (float)v[i];
        if (isinf(hi) && !isinf(v[i]))
            Py_RETURN_NONE;         /* beyond float32: the Python path makes it +-inf with a NaN remainder */
        float lo = (float)(v[i] - (double)hi);
        memcpy(payload + MEAS_HEAD + 8 * i, &hi, 4);
        memcpy(payload + MEAS_HEAD + 8 * i + 4, &lo, 4);
    }
    return frame(payload, MEAS_LEN, seq, sysid, compid, meas_id, meas_extra);
}

/* read_measurement(frame, sysid, compid, out) -> (time_usec, step, flags), the 16 doubles (hi + lo) in
 * ``out`` (a writable float64 buffer of 16); None if ``frame`` is not exactly one unsigned, checked AERO_MEAS
 * frame from (sysid, compid) with a finite step (the Python path then reads it). */
static PyObject *py_read_measurement(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (!ready("read_measurement", nargs, 4))
        return NULL;
    long sysid = PyLong_AsLong(args[1]), compid = PyLong_AsLong(args[2]);
    if (PyErr_Occurred())
        return NULL;
    uint8_t p[MEAS_LEN];
    int from_sys, from_comp;
    int ok = lone_of(args[0], meas_id, meas_extra, meas_size, p, MEAS_LEN, &from_sys, &from_comp);
    if (ok < 0)
        return NULL;
    if (!ok || from_sys != sysid || from_comp != compid || memcmp(p + 10, meas_name, 10) != 0)
        Py_RETURN_NONE;
    double s[MEAS_N];
    for (int i = 0; i < MEAS_N; i++) {
        float hi, lo;
        memcpy(&hi, p + MEAS_HEAD + 8 * i, 4);
        memcpy(&lo, p + MEAS_HEAD + 8 * i + 4, 4);
        s[i] = (double)hi + (double)lo;
    }
    double last = s[MEAS_N - 1];
    if (!isfinite(s[0]) || fabs(s[0]) > 9.0e15 || (isfinite(last) && fabs(last) > 1.0e15))
        Py_RETURN_NONE;             /* a step or flags no integer holds: the Python path says what it says */
    Py_buffer out;
    if (PyObject_GetBuffer(args[3], &out, PyBUF_WRITABLE | PyBUF_C_CONTIGUOUS) < 0)
        return NULL;
    if (out.len != MEAS_N * 8) {
        PyBuffer_Release(&out);
        PyErr_SetString(PyExc_ValueError, "read_measurement: out must hold 16 doubles");
        return NULL;
    }
    memcpy(out.buf, s, sizeof s);
    PyBuffer_Release(&out);
    uint64_t time_usec;
    memcpy(&time_usec, p, 8);
    long long step = (long long)nearbyint(s[0]);          /* Python's round(): half to even */
    long flags = isfinite(last) ? (long)nearbyint(last) : 0;
    return Py_BuildValue("(KLl)", (unsigned long long)time_usec, step, flags);
}

/* pack_command(seq, sysid, compid, time_usec, v0, v1, v_max, target_system, target_component)
 * -> the SET_ACTUATOR_CONTROL_TARGET frame (protocol.command_prepacked packed), or None (a non-finite
 * voltage, or a field out of its range: take the Python path). */
static PyObject *py_pack_command(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (!ready("pack_command", nargs, 9))
        return NULL;
    long seq = PyLong_AsLong(args[0]), sysid = PyLong_AsLong(args[1]), compid = PyLong_AsLong(args[2]);
    unsigned long long time_usec = PyLong_AsUnsignedLongLong(args[3]);
    double v0 = PyFloat_AsDouble(args[4]), v1 = PyFloat_AsDouble(args[5]), v_max = PyFloat_AsDouble(args[6]);
    long ts = PyLong_AsLong(args[7]), tc = PyLong_AsLong(args[8]);
    if (PyErr_Occurred()) {
        PyErr_Clear();
        Py_RETURN_NONE;
    }
    if (!header_ok(seq, sysid, compid) || ts < 0 || ts > 255 || tc < 0 || tc > 255)
        Py_RETURN_NONE;
    double u0 = v0 / v_max, u1 = v1 / v_max;
    if (!isfinite(u0) || !isfinite(u1))
        Py_RETURN_NONE;
    u0 = u0 > 1.0 ? 1.0 : u0 < -1.0 ? -1.0 : u0;
    u1 = u1 > 1.0 ? 1.0 : u1 < -1.0 ? -1.0 : u1;
    float c[8] = {0};
    c[0] = (float)u0;
    c[1] = (float)u1;
    c[2] = (float)(u0 - (double)c[0]);
    c[3] = (float)(u1 - (double)c[1]);
    uint8_t payload[CMD_LEN];
    memcpy(payload, &time_usec, 8);
    memcpy(payload + 8, c, sizeof c);
    payload[40] = 0;                    /* group_mlx */
    payload[41] = (uint8_t)ts;
    payload[42] = (uint8_t)tc;
    return frame(payload, CMD_LEN, seq, sysid, compid, cmd_id, cmd_extra);
}

/* read_command(frame, target_system, target_component) -> (sysid, compid, time_usec, u0, u1); None if
 * ``frame`` is not exactly one unsigned, checked SET_ACTUATOR_CONTROL_TARGET for that target that the
 * vehicle accepts as it is (protocol.read_controls: group 0, finite, remainders within max_remainder,
 * controls[4..7] zero, |u| <= 1): the Python path then routes, refuses or counts it. */
static PyObject *py_read_command(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (!ready("read_command", nargs, 3))
        return NULL;
    long ts = PyLong_AsLong(args[1]), tc = PyLong_AsLong(args[2]);
    if (PyErr_Occurred())
        return NULL;
    uint8_t p[CMD_LEN];
    int sysid, compid;
    int ok = lone_of(args[0], cmd_id, cmd_extra, cmd_size, p, CMD_LEN, &sysid, &compid);
    if (ok < 0)
        return NULL;
    if (!ok || p[40] != 0 || p[41] != ts || p[42] != tc)
        Py_RETURN_NONE;
    float c[8];
    memcpy(c, p + 8, sizeof c);
    for (int i = 0; i < 8; i++)
        if (!isfinite(c[i]))
            Py_RETURN_NONE;
    if (fabs((double)c[2]) > max_remainder || fabs((double)c[3]) > max_remainder)
        Py_RETURN_NONE;
    for (int i = 4; i < 8; i++)
        if (c[i] != 0.0f)
            Py_RETURN_NONE;
    double u0 = (double)c[0] + (double)c[2], u1 = (double)c[1] + (double)c[3];
    if (fabs(u0) > 1.0 || fabs(u1) > 1.0)
        Py_RETURN_NONE;
    uint64_t time_usec;
    memcpy(&time_usec, p, 8);
    return Py_BuildValue("(iiKdd)", sysid, compid, (unsigned long long)time_usec, u0, u1);
}

static PyMethodDef methods[] = {
    {"configure", py_configure, METH_VARARGS, "Hand in the protocol's numbers (step_codec.py does it once)."},
    {"pack_measurement", (PyCFunction)(void (*)(void))py_pack_measurement, METH_FASTCALL, "The AERO_MEAS frame, or None."},
    {"read_measurement", (PyCFunction)(void (*)(void))py_read_measurement, METH_FASTCALL, "AERO_MEAS read, or None."},
    {"pack_command", (PyCFunction)(void (*)(void))py_pack_command, METH_FASTCALL, "The command frame, or None."},
    {"read_command", (PyCFunction)(void (*)(void))py_read_command, METH_FASTCALL, "The command read, or None."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_step_codec", "The per-step frames in C.", -1, methods};

PyMODINIT_FUNC PyInit__step_codec(void)
{
    return PyModule_Create(&module);
}

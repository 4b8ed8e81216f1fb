/* The compiled kernel of plant/drive.py: motors and one object stepped together.
 *
 * Rules of this file
 * ------------------
 * - It is a transcription, operation by operation, of the Python reference it is tested
 *   against (tests/test_plant_drive.py): plant.motor.WheelSubset.step (the exact ZOH of the
 *   motors under the last step's cell forces), plant.integrator.Integrator.step on the
 *   common path (plant.constants_of_motion.ViscousMap.constants, plant.dynamics
 *   .lifted_dynamics and rk4), plant.certificates.changed (the anchor's clearance and the
 *   lift certificate, plant.support_sets.SupportSet.slack) and plant.cell_forces (the viscous
 *   stage moments).  Every expression keeps the reference's operands, operations and
 *   left-to-right order, and the build (setup.py) compiles it with -ffp-contract=off and no
 *   fast-math, so an IEEE double machine gives the reference's bits.
 * - It decides nothing it cannot decide exactly: at the first step that needs anything
 *   else (the anchor must be rebuilt, the supports changed, a non-finite value) it stops
 *   *before* committing that step and says why; plant/drive.py runs that step through the
 *   Python reference and calls it again.
 * - No numpy C API: every array is a C-contiguous buffer of float64 or int64 (the Python
 *   side passes exactly those; anything else is a TypeError).
 *
 * Theory of operation: see plant/drive.py.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

#ifndef DRIVE_SOURCE_SHA256
#define DRIVE_SOURCE_SHA256 "unknown"
#endif

#define CHECK_TOL 1e-12 /* plant.support_sets.CHECK_TOL */

/* why a call stopped (plant/drive.py names them) */
#define DONE 0
#define ANCHOR 1   /* the anchor's clearance ran out: a new anchor is needed */
#define CHANGED 2  /* the supports changed (lift-off slack < 0) */
#define ABNORMAL 3 /* a non-finite or overflowing value */

/* the body buffer (float64, read-write) */
enum {
    B_X, B_Y, B_TH, B_VX, B_VY, B_W, /* state */
    B_INV_M, B_INV_J, B_REACH,
    B_AX, B_AY, B_ATH, B_ACLEAR, /* the anchor's pose and clearance */
    B_LVALID, B_LX, B_LY, B_LSLACK, /* the lift certificate (valid if B_LVALID != 0) */
    B_SCALE, /* mu W / dt (cell forces) */
    B_DT,
    B_LEN
};

/* the support set's pack (float64, read only): a header, then the arrays */
enum { P_NA, P_NU, P_C, P_ROT0, P_ROTX, P_ROTY, P_OX, P_OY, P_QNORM, P_HEAD };

/* the motor ZOH (float64): e^{-a dt}, (1 - e^{-a dt}) / a, damping, dt */
enum { Z_E, Z_G, Z_DAMP, Z_DT, Z_LEN };

typedef struct {
    double k00, k01, k10, k11, f0, f1, q0, q1, t0, bt, e0, ex, ey, e2, l0, l1, l2, ox, oy, im, iJ;
} Consts;

/* plant.dynamics.lifted_dynamics: acc(x, y, vx, vy, w) */
static inline void acc(const Consts *c, double x, double y, double vx, double vy, double w,
                       double *ax, double *ay, double *al)
{
    double X = x - c->ox;
    double Y = y - c->oy;
    double Fx = c->k00 * X + c->k01 * Y + c->f0;
    double Fy = c->k10 * X + c->k11 * Y + c->f1;
    double Lx = c->l0 - c->l2 * X;
    double Ly = c->l1 - c->l2 * Y;
    *ax = (Fx - c->bt * vx + w * Ly) * c->im;
    *ay = (Fy - c->bt * vy - w * Lx) * c->im;
    *al = (c->t0 + c->q0 * X + c->q1 * Y - (X * Fy - Y * Fx) - (Lx * vy - Ly * vx)
           - w * (c->e0 + c->ex * X + c->ey * Y + c->e2 * (X * X + Y * Y)))
          * c->iJ;
}

/* plant.dynamics.rk4: new state (6) and the 20 stage values */
static void rk4(const double *s, double h, const Consts *c, double *out, double *st)
{
    double x = s[0], y = s[1], th = s[2], vx = s[3], vy = s[4], w = s[5];
    double h2 = 0.5 * h;
    double a1, b1, c1, a2, b2, c2, a3, b3, c3, a4, b4, c4;
    acc(c, x, y, vx, vy, w, &a1, &b1, &c1);
    double x2 = x + h2 * vx, y2 = y + h2 * vy, vx2 = vx + h2 * a1, vy2 = vy + h2 * b1,
           w2 = w + h2 * c1;
    acc(c, x2, y2, vx2, vy2, w2, &a2, &b2, &c2);
    double x3 = x + h2 * vx2, y3 = y + h2 * vy2, vx3 = vx + h2 * a2, vy3 = vy + h2 * b2,
           w3 = w + h2 * c2;
    acc(c, x3, y3, vx3, vy3, w3, &a3, &b3, &c3);
    double x4 = x + h * vx3, y4 = y + h * vy3, vx4 = vx + h * a3, vy4 = vy + h * b3,
           w4 = w + h * c3;
    acc(c, x4, y4, vx4, vy4, w4, &a4, &b4, &c4);
    double h6 = h / 6.0;
    out[0] = x + h6 * (vx + 2.0 * vx2 + 2.0 * vx3 + vx4);
    out[1] = y + h6 * (vy + 2.0 * vy2 + 2.0 * vy3 + vy4);
    out[2] = th + h6 * (w + 2.0 * w2 + 2.0 * w3 + w4);
    out[3] = vx + h6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4);
    out[4] = vy + h6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4);
    out[5] = w + h6 * (c1 + 2.0 * c2 + 2.0 * c3 + c4);
    double v[20] = {x, y, vx, vy, w, x2, y2, vx2, vy2, w2,
                    x3, y3, vx3, vy3, w3, x4, y4, vx4, vy4, w4};
    memcpy(st, v, sizeof v);
}

/* the integer rotation R(k 90 deg) of plant.motor.rotation_matrices, as doubles */
static inline void rotation(long long k, double *r00, double *r01, double *r10, double *r11)
{
    static const long long C[4] = {1, 0, -1, 0}, S[4] = {0, 1, 0, -1};
    long long m = ((k % 4) + 4) % 4;
    long long c = C[m], s = S[m];
    *r00 = (double)c;
    *r01 = (double)(-s);
    *r10 = (double)s;
    *r11 = (double)c;
}

/* (x0, x1) <- (a x0 + b x1, c x0 + d x1) as einsum sums them: 0 + a x0, then + b x1 */
static inline void apply2(double a, double b, double c, double d, double *x0, double *x1)
{
    double y0 = 0.0 + a * *x0;
    y0 = y0 + b * *x1;
    double y1 = 0.0 + c * *x0;
    y1 = y1 + d * *x1;
    *x0 = y0;
    *x1 = y1;
}

typedef struct {
    Py_buffer b;
    int held;
} Buf;

static int get(PyObject *o, Buf *buf, int writable, char kind, Py_ssize_t min_items,
               const char *name)
{
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(o, &buf->b, flags) < 0)
        return -1;
    buf->held = 1;
    const char *f = buf->b.format ? buf->b.format : "B";
    if (*f == '<' || *f == '=' || *f == '@')
        f++;
    int ok = buf->b.itemsize == 8 &&
             ((kind == 'd' && strcmp(f, "d") == 0) ||
              (kind == 'q' && (strcmp(f, "q") == 0 || strcmp(f, "l") == 0)));
    if (!ok) {
        PyErr_Format(PyExc_TypeError, "%s: must be a C-contiguous %s buffer", name,
                     kind == 'd' ? "float64" : "int64");
        return -1;
    }
    if (buf->b.len / 8 < min_items) {
        PyErr_Format(PyExc_ValueError, "%s: needs at least %zd items, has %zd", name,
                     min_items, buf->b.len / 8);
        return -1;
    }
    return 0;
}

static void release(Buf *bufs, int n)
{
    for (int i = 0; i < n; i++)
        if (bufs[i].held)
            PyBuffer_Release(&bufs[i].b);
}

PyDoc_STRVAR(drive_doc,
"drive(pack, active, body, v, travel, c, sel, rot, zoh, cf, V, clear, add, out, last,\n"
"      n_steps)\n"
"-> (steps, why)\n\n"
"Up to n_steps coupled motor + plant steps of one object (plant/drive.py says what each\n"
"argument holds). add: 0 cf[act] = f at every step; 1 at the first step cf[clear] = 0 then\n"
"cf[act] += f, then cf[act] = f; 2 at every step cf[clear] = 0 then cf[act] += f (one of\n"
"several objects). Returns the number of steps committed and why it stopped (0: all done,\n"
"1: the anchor must be rebuilt at the state left in out[steps], 2: the supports changed,\n"
"3: a non-finite value).");

enum { A_PACK, A_ACTIVE, A_BODY, A_V, A_TRAV, A_C, A_SEL, A_ROT, A_ZOH, A_CF, A_VW, A_CLEAR,
       A_OUT, A_LAST, A_N };

static PyObject *drive(PyObject *self, PyObject *args)
{
    PyObject *o[A_N];
    Py_ssize_t n_steps;
    int add;
    Buf bufs[A_N];
    memset(bufs, 0, sizeof bufs);
    if (!PyArg_ParseTuple(args, "OOOOOOOOOOOOiOOn", &o[0], &o[1], &o[2], &o[3], &o[4], &o[5],
                          &o[6], &o[7], &o[8], &o[9], &o[10], &o[11], &add, &o[12], &o[13],
                          &n_steps))
        return NULL;
    if (add < 0 || add > 2) {
        PyErr_SetString(PyExc_ValueError, "add: must be 0, 1 or 2");
        return NULL;
    }
    static const char *names[A_N] = {"pack", "active", "body", "v", "travel", "c", "sel",
                                     "rot", "zoh", "cf", "V", "clear", "out", "last"};
    static const char kinds[A_N] = {'d', 'q', 'd', 'd', 'd', 'd', 'q', 'q', 'd', 'd', 'd',
                                    'q', 'd', 'd'};
    static const int wr[A_N] = {0, 0, 1, 1, 1, 0, 0, 0, 0, 1, 1, 0, 1, 1};
    for (int i = 0; i < A_N; i++) {
        if (get(o[i], &bufs[i], wr[i], kinds[i], 0, names[i]) < 0) {
            release(bufs, A_N);
            return NULL;
        }
    }
#define LEN(i) (bufs[i].b.len / 8)
#define D(i) ((double *)bufs[i].b.buf)
#define Q(i) ((long long *)bufs[i].b.buf)
    const double *pack = D(A_PACK);
    const char *bad = NULL;
    Py_ssize_t nA = 0, nU = 0, ns = LEN(A_SEL), ncell = LEN(A_CF) / 2;
    if (LEN(A_PACK) < P_HEAD)
        bad = "pack: too short";
    else {
        nA = (Py_ssize_t)pack[P_NA];
        nU = (Py_ssize_t)pack[P_NU];
        if (LEN(A_PACK) != P_HEAD + 2 * nA * 9 + nA * 3 + nA * 2 + nU * 3 + nU)
            bad = "pack: wrong length for its n_A, n_U";
    }
    if (!bad && LEN(A_ACTIVE) != nA)
        bad = "active: must have n_A items";
    if (!bad && LEN(A_BODY) != B_LEN)
        bad = "body: wrong length";
    if (!bad && (LEN(A_V) != 2 * ns || LEN(A_TRAV) != 2 * ns || LEN(A_C) != 2 * ns))
        bad = "v, travel, c: must be (len(sel), 2)";
    if (!bad && LEN(A_ROT) != 0 && LEN(A_ROT) != ns)
        bad = "rot: must be empty or have len(sel) items";
    if (!bad && LEN(A_ZOH) != Z_LEN)
        bad = "zoh: wrong length";
    if (!bad && (LEN(A_VW) != 2 * ncell || LEN(A_CF) != 2 * ncell))
        bad = "cf, V: must be (n_cells, 2)";
    if (!bad && (n_steps < 0 || LEN(A_OUT) < 6 * n_steps))
        bad = "out: must hold (n_steps, 6)";
    if (!bad && LEN(A_LAST) != 35)
        bad = "last: must hold 35 values";
    const long long *active = Q(A_ACTIVE), *sel = Q(A_SEL), *clear = Q(A_CLEAR);
    for (Py_ssize_t i = 0; !bad && i < nA; i++)
        if (active[i] < 0 || active[i] >= ncell)
            bad = "active: cell index out of range";
    for (Py_ssize_t i = 0; !bad && i < ns; i++)
        if (sel[i] < 0 || sel[i] >= ncell)
            bad = "sel: cell index out of range";
    for (Py_ssize_t i = 0; !bad && i < LEN(A_CLEAR); i++)
        if (clear[i] < 0 || clear[i] >= ncell)
            bad = "clear: cell index out of range";
    if (bad) {
        release(bufs, A_N);
        PyErr_SetString(PyExc_ValueError, bad);
        return NULL;
    }
    double *body = D(A_BODY), *v = D(A_V), *trav = D(A_TRAV), *cf = D(A_CF), *VW = D(A_VW);
    double *out = D(A_OUT), *last = D(A_LAST);
    const double *cd = D(A_C), *zoh = D(A_ZOH);
    const long long *rot = LEN(A_ROT) ? Q(A_ROT) : NULL;
    Py_ssize_t nclear = LEN(A_CLEAR);
    int adding = add != 0; /* cf[clear] = 0; cf[act] += f (else cf[act] = f): see add */

    const double *Amap = pack + P_HEAD;      /* (2 nA, 9) ViscousMap.A */
    const double *M = Amap + 2 * nA * 9;     /* (nA, 3) SupportGeometry.M */
    const double *perp = M + 3 * nA;         /* (nA, 2) SupportSet.perp */
    const double *Qm = perp + 2 * nA;        /* (nU, 3) SupportSet.Q */
    const double *mask = Qm + 3 * nU;        /* (nU,) carrying: 1.0, lifted: 0.0 */

    Consts k;
    k.bt = pack[P_C];
    k.e0 = pack[P_ROT0];
    k.ex = pack[P_ROTX];
    k.ey = pack[P_ROTY];
    k.e2 = -pack[P_C];
    k.l0 = k.l1 = k.l2 = 0.0;
    k.ox = pack[P_OX];
    k.oy = pack[P_OY];
    k.im = body[B_INV_M];
    k.iJ = body[B_INV_J];
    const double qnorm = pack[P_QNORM];
    const double e = zoh[Z_E], g = zoh[Z_G], damping = zoh[Z_DAMP], wdt = zoh[Z_DT];
    const double h = body[B_DT];

    double *nv = NULL, *ntrav = NULL, *VA = NULL, *oldV = NULL;
    int why = DONE;
    Py_ssize_t j = 0;
    nv = PyMem_Malloc(sizeof(double) * (6 * ns + 2 * nA + 1));
    if (!nv) {
        release(bufs, A_N);
        return PyErr_NoMemory();
    }
    ntrav = nv + 2 * ns;
    VA = ntrav + 2 * ns;
    oldV = VA + 2 * nA;

    Py_BEGIN_ALLOW_THREADS
    for (j = 0; j < n_steps; j++) {
        /* --- motors (WheelSubset.step): the load is the last step's cell forces */
        for (Py_ssize_t i = 0; i < ns; i++) {
            Py_ssize_t ci = (Py_ssize_t)sel[i];
            double f0 = cf[2 * ci], f1 = cf[2 * ci + 1];
            double r00 = 1.0, r01 = 0.0, r10 = 0.0, r11 = 1.0;
            if (rot) { /* einsum("nji,nj->ni", R, f): R^T f */
                rotation(rot[i], &r00, &r01, &r10, &r11);
                apply2(r00, r10, r01, r11, &f0, &f1);
            }
            double force0 = cd[2 * i] - f0, force1 = cd[2 * i + 1] - f1;
            double vinf0 = force0 / damping, vinf1 = force1 / damping;
            double dv0 = v[2 * i] - vinf0, dv1 = v[2 * i + 1] - vinf1;
            ntrav[2 * i] = trav[2 * i] + (vinf0 * wdt + dv0 * g);
            ntrav[2 * i + 1] = trav[2 * i + 1] + (vinf1 * wdt + dv1 * g);
            double n0 = vinf0 + dv0 * e, n1 = vinf1 + dv1 * e;
            nv[2 * i] = n0;
            nv[2 * i + 1] = n1;
            if (rot) /* einsum("nij,nj->ni", R, v): R v */
                apply2(r00, r01, r10, r11, &n0, &n1);
            oldV[2 * i] = VW[2 * ci]; /* put back if the step is not committed */
            oldV[2 * i + 1] = VW[2 * ci + 1];
            VW[2 * ci] = n0;
            VW[2 * ci + 1] = n1;
        }
        /* --- constants of motion (ViscousMap.constants): rows summed in order */
        for (Py_ssize_t i = 0; i < nA; i++) {
            VA[2 * i] = VW[2 * active[i]];
            VA[2 * i + 1] = VW[2 * active[i] + 1];
        }
        double gg[9];
        for (int q = 0; q < 9; q++)
            gg[q] = VA[0] * Amap[q];
        for (Py_ssize_t r = 1; r < 2 * nA; r++)
            for (int q = 0; q < 9; q++)
                gg[q] = gg[q] + VA[r] * Amap[9 * r + q];
        {
            int finite = 1;
            for (int q = 0; q < 9; q++)
                finite &= isfinite(gg[q]) && fabs(gg[q]) < 1e300;
            if (!finite) {
                why = ABNORMAL;
                goto bail;
            }
        }
        k.k00 = gg[1];
        k.k01 = gg[2];
        k.k10 = gg[4];
        k.k11 = gg[5];
        k.f0 = gg[0];
        k.f1 = gg[3];
        k.q0 = gg[7];
        k.q1 = gg[8];
        k.t0 = gg[6];
        /* --- the RK4 step */
        double s0[6], s1[6], st[20];
        memcpy(s0, body, sizeof s0);
        rk4(s0, h, &k, s1, st);
        {
            int finite = 1;
            for (int q = 0; q < 6; q++)
                finite &= isfinite(s1[q]);
            if (!finite) {
                why = ABNORMAL;
                goto bail;
            }
        }
        /* --- the step-end certificate (certificates.changed) */
        double x = s1[0], y = s1[1], th = s1[2];
        double d = fabs(x - body[B_AX]) + fabs(y - body[B_AY]) + body[B_REACH] * fabs(th - body[B_ATH]);
        if (d >= body[B_ACLEAR]) {
            why = ANCHOR; /* out[j]: the step's end, for the new anchor (not committed) */
            memcpy(out + 6 * j, s1, sizeof s1);
            goto bail;
        }
        if (!(body[B_LVALID] != 0.0 &&
              (fabs(x - body[B_LX]) + fabs(y - body[B_LY])) * qnorm < body[B_LSLACK])) {
            /* SupportSet.slack: Q_i . [1, X, Y] left to right, min / max over the cells */
            double X = x - k.ox, Y = y - k.oy;
            double smin = INFINITY, lmax = -INFINITY;
            int lifted = 0;
            for (Py_ssize_t i = 0; i < nU; i++) {
                double val = Qm[3 * i] + Qm[3 * i + 1] * X + Qm[3 * i + 2] * Y;
                if (mask[i] != 0.0) {
                    if (val < smin || isnan(val))
                        smin = val;
                } else {
                    lifted = 1;
                    if (val > lmax || isnan(val))
                        lmax = val;
                }
            }
            double slack = smin + CHECK_TOL;
            if (lifted) {
                double other = CHECK_TOL - lmax;
                if (other < slack) /* Python's min(slack, other) */
                    slack = other;
            }
            if (isnan(slack)) {
                why = ABNORMAL;
                goto bail;
            }
            if (slack < 0.0) {
                why = CHANGED;
                goto bail;
            }
            body[B_LVALID] = 1.0;
            body[B_LX] = x;
            body[B_LY] = y;
            body[B_LSLACK] = slack;
        }
        /* --- commit the step */
        memcpy(v, nv, sizeof(double) * 2 * ns);
        memcpy(trav, ntrav, sizeof(double) * 2 * ns);
        memcpy(body, s1, sizeof s1);
        memcpy(out + 6 * j, s1, sizeof s1);
        memcpy(last, s0, sizeof s0);
        memcpy(last + 6, st, sizeof st);
        memcpy(last + 26, gg, sizeof gg);
        /* --- cell forces (cell_forces.stage_moments, viscous_cell_forces) */
        {
            const double ox = k.ox, oy = k.oy;
            double X1 = st[0] - ox, Y1 = st[1] - oy, X2 = st[5] - ox, Y2 = st[6] - oy;
            double X3 = st[10] - ox, Y3 = st[11] - oy, X4 = st[15] - ox, Y4 = st[16] - oy;
            double o1 = h / 6.0 * body[B_SCALE];
            double o2 = 2.0 * o1;
            double Z[3][4] = {{o1, o2, o2, o1},
                              {o1 * X1, o2 * X2, o2 * X3, o1 * X4},
                              {o1 * Y1, o2 * Y2, o2 * Y3, o1 * Y4}};
            double Qs[4][4] = {
                {1.0, st[2] + st[4] * Y1, st[3] - st[4] * X1, st[4]},
                {1.0, st[7] + st[9] * Y2, st[8] - st[9] * X2, st[9]},
                {1.0, st[12] + st[14] * Y3, st[13] - st[14] * X3, st[14]},
                {1.0, st[17] + st[19] * Y4, st[18] - st[19] * X4, st[19]},
            };
            double m[3][4];
            for (int r = 0; r < 3; r++)
                for (int q = 0; q < 4; q++) {
                    double acc_ = Z[r][0] * Qs[0][q];
                    for (int s = 1; s < 4; s++)
                        acc_ = acc_ + Z[r][s] * Qs[s][q];
                    m[r][q] = acc_;
                }
            if (adding) { /* the rows written last time (CellForces.update) */
                for (Py_ssize_t i = 0; i < nclear; i++) {
                    cf[2 * clear[i]] = 0.0;
                    cf[2 * clear[i] + 1] = 0.0;
                }
            }
            for (Py_ssize_t i = 0; i < nA; i++) {
                double Mm[4];
                for (int q = 0; q < 4; q++) {
                    double acc_ = M[3 * i] * m[0][q];
                    acc_ = acc_ + M[3 * i + 1] * m[1][q];
                    acc_ = acc_ + M[3 * i + 2] * m[2][q];
                    Mm[q] = acc_;
                }
                double fx = VA[2 * i] * Mm[0];
                double fy = VA[2 * i + 1] * Mm[0];
                fx = fx - Mm[1];
                fy = fy - Mm[2];
                fx = fx + perp[2 * i] * Mm[3];
                fy = fy + perp[2 * i + 1] * Mm[3];
                Py_ssize_t ci = (Py_ssize_t)active[i];
                if (adding) { /* cf[act] += f on cleared rows */
                    cf[2 * ci] = cf[2 * ci] + fx;
                    cf[2 * ci + 1] = cf[2 * ci + 1] + fy;
                } else {
                    cf[2 * ci] = fx;
                    cf[2 * ci + 1] = fy;
                }
            }
            if (add != 2)
                adding = 0; /* from now on the same rows: cf[act] = f */
        }
        continue;
    bail: /* the step is not committed: the wheel speeds as they were */
        for (Py_ssize_t i = ns - 1; i >= 0; i--) {
            Py_ssize_t ci = (Py_ssize_t)sel[i];
            VW[2 * ci] = oldV[2 * i];
            VW[2 * ci + 1] = oldV[2 * i + 1];
        }
        break;
    }
    Py_END_ALLOW_THREADS
    PyMem_Free(nv);
    release(bufs, A_N);
    return Py_BuildValue("ni", j, why);
}

static PyMethodDef methods[] = {
    {"drive", drive, METH_VARARGS, drive_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "plant._drive",
    "The compiled kernel of plant.drive (motors and one object stepped together).", -1,
    methods,
};

PyMODINIT_FUNC PyInit__drive(void)
{
    PyObject *m = PyModule_Create(&module);
    if (m == NULL)
        return NULL;
    if (PyModule_AddStringConstant(m, "SOURCE_SHA256", DRIVE_SOURCE_SHA256) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}

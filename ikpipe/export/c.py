"""Learned J† as one dependency-free C99 module (thesis §6.4.3, Figure 6-24 steps
3-5; Appendix E is the thesis' hand-written version of the same computation).

The generated ``PREFIX_pinv`` computes, with no allocation and no mutable state:
the model's input features (joint angles, or sin/cos; q₁ dropped with
``base_rotation``; or the robot's Jacobian, straight-line code from its DH table as
the exported DLS uses), the family's regressor (per group: mapminmax of the input,
the layers, the reverse mapminmax of the outputs, scattered into J†), and then,
with ``base_rotation``, J† ← J†(q₁=0)·blockdiag(Rz(s·q₁))ᵀ (s = ±1, joint 1 about the
base's ±z axis: ``model.base_rotation_sign_``). It returns the region
guard's status (:meth:`Model.region_status`: 0 inside the working region the model
was trained on, else the OR of ``PREFIX_OUTSIDE_JOINT_BOX`` and
``PREFIX_OUTSIDE_TASK_REGION``), computed by ``static int PREFIX_region(q)`` as
straight-line code: joint-box comparisons and, for a task region, the TCP position
and tool z axis from the symbolic forward kinematics against the reference pose's
constants (:func:`.dls_c.region_status_c`); 0 for a model without a region.
``PREFIX_step`` integrates θ̇ = J†·ẋ and returns the same status;
``PREFIX_pinv_batch`` computes J† for n configurations (:func:`.cbuild.interface_source`).
The mlp's tansig is :func:`tansig_c`, not the C library's tanh (3.4 times slower at -O2,
where it took most of the call), applied a layer at a time two lanes at once (GCC/Clang vector
extensions, scalar elsewhere, the same bits either way): the thesis-size Titan MLP then takes
as long at -O2 as at -O3 -march=native -ffast-math (bench/export.py).

The regressor part comes from the family's generator in :data:`MODEL_SOURCES`,
``source(model, name) -> str``: C text defining
``static void NAME(const double x[N_IN], double y[DOF*TASK])`` (plus any
``static const`` data) that maps the input features ``x`` = ``model.input_features(q)``
to all flattened J† elements before the base rotation.
"""

from __future__ import annotations

import decimal
import functools

import numpy as np

from ..errors import IkpipeError
from .cbuild import (CFLAGS, CExport, c_array, c_double, check_prefix, header, interface_source, mapminmax_c,
                     mapminmax_reverse_c, run_harness)
from .fuzzy_c import anfis_c_source, fuzzy_ga_c_source
from .kernels_c import kernel_c_source
from .verify import (C_TOLERANCE, N_VERIFY, Check, check, model_allowed_error, model_configurations,
                     pinv_element_name, status_check, step_reference)


TANSIG_STEP = 16
"""Nodes per unit argument of the tansig table: tanh(j/16), j = 0 … TANSIG_NODES − 1."""

TANSIG_SATURATE = 19.1
"""|n| from which tanh(n) rounds to ±1 in double (1 − tanh(n) < 2⁻⁵⁴ above 19.06)."""

TANSIG_NODES = int(TANSIG_SATURATE * TANSIG_STEP) + 2
"""Table length: |n| < TANSIG_SATURATE rounds to a node index of at most 306."""

ROUNDING_SHIFT = "6755399441055744.0"
"""1.5·2⁵²: adding it to x with |x| < 2⁵¹ leaves round(x) in a double's integer bits."""


def _tanh_node(j: int) -> float:
    """tanh(j/TANSIG_STEP) correctly rounded to double (50-digit decimal arithmetic)."""
    with decimal.localcontext() as ctx:
        ctx.prec = 50
        e = (decimal.Decimal(2 * j) / TANSIG_STEP).exp()
        return float((e - 1) / (e + 1))


@functools.cache
def tansig_c() -> str:
    """C text defining ``static double ikpipe_tansig(double n)`` = tanh(n) (MATLAB's tansig,
    2/(1 + exp(−2n)) − 1, as in Appendix E), its ``static const`` node table and
    ``static void ikpipe_tansig_layer(double *v, int n)``, the same in place on ``n`` values."""
    nodes = c_array([_tanh_node(j) for j in range(TANSIG_NODES)])
    return f"""
/* tansig(n) = 2/(1 + exp(-2n)) - 1 = tanh(n) (MATLAB's tansig, as in Appendix E), within 3 ulp
 * of the correctly rounded tanh (checked by ikpipe's tests); NaN stays NaN, -0 stays -0, +-inf
 * give +-1. |n| = c + d with c = j/{TANSIG_STEP} the nearest node, |d| <= 1/{2 * TANSIG_STEP}, and by the addition
 * theorem tanh|n| = (T + t)/(1 + T t), T = tanh(c) from the correctly rounded table, t = tanh(d)
 * from its odd Taylor series to d^9 (truncation < 1e-17 relative). Nothing cancels (T + t >= T/2
 * for j >= 1, T = 0 for j = 0), so small arguments keep full relative accuracy, unlike
 * 1 - 2/(exp(2n) + 1). -ffast-math would fold the rounding to a node away: there the C
 * library's tanh, which such builds vectorise. */
#ifdef __FAST_MATH__
#define ikpipe_tansig tanh

static void ikpipe_tansig_layer(double *v, int n)
{{
    int j;
    for (j = 0; j < n; ++j) v[j] = tanh(v[j]);   /* the form such builds vectorise */
}}
#else
static const double ikpipe_tanh_node[{TANSIG_NODES}] = {nodes};

static double ikpipe_tansig(double n)
{{
    const double a = fabs(n);
    double k, d, z, t, c;
    if (!(a < {c_double(TANSIG_SATURATE)}))
        return a == a ? copysign(1.0, n) : n;
    k = a * {c_double(TANSIG_STEP)} + {ROUNDING_SHIFT};   /* round(a*{TANSIG_STEP}): assigning drops excess precision */
    k -= {ROUNDING_SHIFT};
    d = a - k * {c_double(1.0 / TANSIG_STEP)};   /* exact (Sterbenz) */
    z = d * d;
    t = d + d * z * ((((62.0 / 2835.0) * z - 17.0 / 315.0) * z + 2.0 / 15.0) * z - 1.0 / 3.0);
    c = ikpipe_tanh_node[(int)k];
    return copysign((c + t) / (1.0 + c * t), n);
}}

/* tansig of a layer's n outputs in place. GCC and Clang take two at a time in vector registers
 * (SSE2 on x86-64) with the very same operations per lane, so the values are ikpipe_tansig's bit
 * for bit; a pair with a saturated, infinite or NaN entry goes through ikpipe_tansig. */
#if defined(__GNUC__)
typedef double ikpipe_v2d __attribute__((vector_size(16)));
typedef long long ikpipe_v2i __attribute__((vector_size(16)));
#endif
static void ikpipe_tansig_layer(double *v, int n)
{{
    int j = 0;
#if defined(__GNUC__)
    const ikpipe_v2i sign = (ikpipe_v2i)((ikpipe_v2d){{-0.0, -0.0}});
    for (; j + 1 < n; j += 2) {{
        ikpipe_v2d x, a, k, d, z, t, c, r;
        __builtin_memcpy(&x, v + j, sizeof x);
        a = (ikpipe_v2d)((ikpipe_v2i)x & ~sign);
        if (!(a[0] < {c_double(TANSIG_SATURATE)} && a[1] < {c_double(TANSIG_SATURATE)})) {{
            v[j] = ikpipe_tansig(v[j]);
            v[j + 1] = ikpipe_tansig(v[j + 1]);
            continue;
        }}
        k = a * {c_double(TANSIG_STEP)} + {ROUNDING_SHIFT};
        k -= {ROUNDING_SHIFT};
        d = a - k * {c_double(1.0 / TANSIG_STEP)};
        z = d * d;
        t = d + d * z * ((((62.0 / 2835.0) * z - 17.0 / 315.0) * z + 2.0 / 15.0) * z - 1.0 / 3.0);
        c = (ikpipe_v2d){{ikpipe_tanh_node[(int)k[0]], ikpipe_tanh_node[(int)k[1]]}};
        r = (c + t) / (1.0 + c * t);
        r = (ikpipe_v2d)(((ikpipe_v2i)r & ~sign) | ((ikpipe_v2i)x & sign));   /* copysign(r, x) */
        __builtin_memcpy(v + j, &r, sizeof r);
    }}
#endif
    for (; j < n; ++j) v[j] = ikpipe_tansig(v[j]);
}}
#endif
"""


def _layer_c(w: str, b: str, n_prev: int, n_out: int, src: str, dst: str) -> list[str]:
    """C for ``dst = W src + b`` with W stored ``[input][neuron]``: blocks of neurons whose
    accumulators stay in registers over the input loop (each sum still runs in input order)."""
    block = next(k for k in (10, 8, 6, 5, 4, 3, 2, 1) if n_out % k == 0)
    acc = [f"a{k}" for k in range(block)]
    return [f"    for (j = 0; j < {n_out}; j += {block}) {{",
            "        double " + ", ".join(f"{a} = {b}[j + {k}]" for k, a in enumerate(acc)) + ";",
            f"        for (i = 0; i < {n_prev}; ++i) {{",
            f"            const double in = {src}[i];",
            f"            const double *wi = {w}[i] + j;",
            *(f"            {a} += wi[{k}] * in;" for k, a in enumerate(acc)),
            "        }",
            *(f"        {dst}[j + {k}] = {a};" for k, a in enumerate(acc)),
            "    }"]


def mlp_c_source(model, name: str) -> str:
    """C for the mlp family: one function per network (group), weights as static const arrays.

    Weight matrices are stored transposed, ``[input][neuron]``, so a block of
    neurons reads contiguous weights per input and no sum is reordered (the C
    compiler may not reassociate them); the text export keeps the thesis'
    ``[neuron][input]`` order.
    """
    parts = [tansig_c()]
    calls = []
    for g, net in enumerate(model.networks_):
        p = f"{name}_g{g}"
        w, b = [np.asarray(a, np.float64) for a in net["weights"]], [np.asarray(a, np.float64) for a in net["biases"]]
        n_in = w[0].shape[1]
        width = max([n_in] + [m.shape[0] for m in w])
        data, body = mapminmax_c(p, net, "i")
        src, dst = "u", "v"
        for layer, (wl, bl) in enumerate(zip(w, b), start=1):
            n_out, n_prev = wl.shape
            data.append(f"static const double {p}_w{layer}[{n_prev}][{n_out}] = {c_array(wl.T)};")
            data.append(f"static const double {p}_b{layer}[{n_out}] = {c_array(bl)};")
            body += _layer_c(f"{p}_w{layer}", f"{p}_b{layer}", n_prev, n_out, src, dst)
            if layer < len(w):   # a separate pass over the layer: two lanes at a time
                body.append(f"    ikpipe_tansig_layer({dst}, {n_out});")
            src, dst = dst, src
        out_data, out_body = mapminmax_reverse_c(p, net, "j", src)
        data += out_data
        body += out_body
        sizes = " -> ".join(str(s) for s in [n_in] + [m.shape[0] for m in w])
        parts.append(f"/* network {g + 1} ({sizes}, tansig hidden layers, linear output) */\n" + "\n".join(data))
        parts.append(f"static void {p}(const double *x, double *y)\n{{\n    double u[{width}], v[{width}];\n"
                     f"    int i, j;\n" + "\n".join(body) + "\n}\n")
        calls.append(f"    {p}(x, y);")
    parts.append(f"static void {name}(const double *x, double *y)\n{{\n" + "\n".join(calls) + "\n}\n")
    return "\n".join(parts)


MODEL_SOURCES = {"mlp": mlp_c_source, "rbf": kernel_c_source, "grnn": kernel_c_source,
                 "anfis": anfis_c_source, "fuzzy_ga": fuzzy_ga_c_source}
"""Family → generator of its regressor's C (see the module docstring)."""


def _features_c(model) -> tuple[list[str], int]:
    """C statements filling ``x[]`` like Model.input_features, and the feature count."""
    if model.features_ == "jacobian":
        from .dls_c import jacobian_c
        robot = model.feature_robot_
        return [jacobian_c(robot, "x")], robot.task_dim * robot.dof
    lines, k = [], 0
    for j in model.input_joints_:
        if model.features_ == "angles" or not model.revolute_[j]:
            lines.append(f"    x[{k}] = q[{j}];")
            k += 1
        else:
            lines += [f"    x[{k}] = sin(q[{j}]);", f"    x[{k + 1}] = cos(q[{j}]);"]
            k += 2
    return lines, k


def _rotation_c(model, up: str) -> list[str]:
    """C applying J† ← J†·blockdiag(Rz(s·q₁))ᵀ over the task rows (preprocessing.task_rotation,
    s = ``model.base_rotation_sign_``)."""
    task = list(model.task_)
    pairs = [(task.index(a), task.index(b)) for a, b in (("x", "y"), ("wx", "wy")) if a in task]
    if not (model.base_rotation_ and pairs):
        return []
    angle = "q[0]" if model.base_rotation_sign_ == 1 else "-q[0]"   # cos, sin of −q₁ as Python takes them
    lines = ["    {", f"        const double c = cos({angle}), s = sin({angle});", "        int r;",
             f"        for (r = 0; r < {up}_DOF; ++r) {{", f"            double *row = pinv + r * {up}_TASK;"]
    for i, j in pairs:
        lines += [f"            const double a{i} = row[{i}], b{i} = row[{j}];",
                  f"            row[{i}] = a{i} * c - b{i} * s;", f"            row[{j}] = a{i} * s + b{i} * c;"]
    return lines + ["        }", "    }"]


def generate(model, prefix: str = "ikpipe") -> CExport:
    """C module (``PREFIX.c``, ``PREFIX.h``) computing ``model``'s J† as its predict does."""
    check_prefix(prefix)
    source = MODEL_SOURCES.get(model.family)
    if source is None:
        raise IkpipeError(f"C export not supported for {model.family} yet; export it as "
                          f"--format onnx or text if available, or use an mlp model")
    up = prefix.upper()
    feats, n_in = _features_c(model)
    regressor = source(model, f"{prefix}_model")
    guard, status = "", "0"
    if getattr(model, "region_", None) is not None:
        from .dls_c import region_status_c
        guard, status = region_status_c(model.robot_, model.region_, f"{prefix}_region", up)
    dof, task = model.dof_, model.task_dim_
    about = " (joint 1 about -z: angle -q1)" if model.base_rotation_sign_ == -1 else ""
    source = f"""/* {prefix}.c: learned J-dagger of {model.robot_name_ or 'the robot'} ({model.family} family),
 * generated by ikpipe from a model trained on dataset {model.dataset_hash_ or 'unknown'}; do not edit.
 * Thesis section 6.4.3, Figure 6-24 steps 3-5. Features: {model.features_}, base_rotation: {model.base_rotation_}{about}. */
#include <math.h>
#include "{prefix}.h"
{regressor}
{guard}
int {prefix}_pinv(const double q[{up}_DOF], double pinv[{up}_DOF * {up}_TASK])
{{
    double x[{n_in}];
{chr(10).join(feats)}
    {prefix}_model(x, pinv);
{chr(10).join(_rotation_c(model, up))}
    return {status};
}}
{interface_source(prefix)}"""
    hdr = header(prefix, dof, task, f"learned J-dagger of {model.robot_name_ or 'the robot'} "
                                    f"({model.family}), task {' '.join(model.task_)}")
    return CExport(prefix, dof, task, {f"{prefix}.c": source, f"{prefix}.h": hdr})


def verify(export: CExport, model, robot, n: int = N_VERIFY, seed: int = 0, dt: float = 0.01,
           tolerance: float = C_TOLERANCE, flags=None) -> list[Check]:
    """Compile (with ``flags``, default CFLAGS) and run ``export`` on the seeded configurations of
    :func:`.verify.model_configurations` (``n`` from the joint box, up to ``n // 2`` inside the
    model's region); compare J† and one step with ``model.predict`` and the status with
    ``model.region_status`` (exactly). Raises VerificationError beyond ``tolerance`` or where a
    status differs."""
    q = model_configurations(model, robot, n, seed)
    xdot = np.random.default_rng(seed + 1).uniform(-1.0, 1.0, (len(q), robot.task_dim))
    pinv_c, q_next_c, status_c = run_harness(export, q, xdot, dt, flags or CFLAGS)
    pinv_py = model.predict(q)
    allowed, note = model_allowed_error(model, q, pinv_py, tolerance)
    return [check(f"C {model.family} pinv", pinv_c, pinv_py, tolerance, q, pinv_element_name(robot.task_dim),
                  allowed, note),
            check(f"C {model.family} step", q_next_c, step_reference(q, pinv_py, xdot, dt), tolerance, q,
                  lambda e: f"q[{e}] after one step", allowed, note),
            status_check(f"C {model.family} status", status_c, model.region_status(q), q)]


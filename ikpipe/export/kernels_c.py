"""C regressor of the Gaussian-kernel families ``rbf`` and ``grnn`` for the C export
(export/c.py; thesis §4.2.3-4.2.4).

Per group, one kernel sum over the stored neurons, in the order Python evaluates it:
u = mapminmax(x); d²_j = Σ_k (u_k − c_jk)² (k ascending); a_j = exp(−b²·d²_j); then

- rbf:  y_n = Σ_j a_j·W[j] + bias;
- grnn: y_n = Σ_j a_j·T[j] / Σ_j a_j, or T[nearest] when Σ_j a_j is below the smallest
  normal double (the fallback of :func:`ikpipe.models.grnn.grnn_predict`);

and y = (y_n + 1)·(y_max − y_min)/2 + y_min scattered into J†. exp is skipped below −745.2,
where it is exactly 0 in double (its underflow path is slow, and most neurons are far). Python sums with BLAS in
another order, so the two agree to rounding (checked by ``export.c.verify``), not bitwise.
Centres and weights are ``static const`` tables ``[neuron][input]`` / ``[neuron][output]``:
one pass over contiguous memory per call, O(neurons·(inputs + outputs)) work.
"""

from __future__ import annotations

import numpy as np

from ..errors import IkpipeError
from .cbuild import c_array, c_double, mapminmax_c, mapminmax_reverse_c

DBL_MIN_C = "2.2250738585072014e-308"   # DBL_MIN without <float.h> (the header promises only <math.h>)


def kernel_c_source(model, name: str) -> str:
    """C text defining ``static void NAME(const double *x, double *y)`` for an rbf or grnn model."""
    if model.family not in ("rbf", "grnn"):
        raise IkpipeError(f"kernel C export handles rbf and grnn models, not {model.family}")
    parts, calls = [], []
    for g, sub in enumerate(model.submodels_):
        p = f"{name}_g{g}"
        centres = np.asarray(sub["centres"], np.float64)
        table = np.asarray(sub["weights"] if model.family == "rbf" else sub["targets"], np.float64)
        n_neurons, n_in = centres.shape
        n_out = table.shape[1]
        b = float(sub["b"])
        in_data, in_body = mapminmax_c(p, sub, "k")
        out_data, out_body = mapminmax_reverse_c(p, sub, "k", "acc")
        data = [*in_data,
                f"static const double {p}_c[{n_neurons}][{n_in}] = {c_array(centres, indent='')};",
                f"static const double {p}_t[{n_neurons}][{n_out}] = {c_array(table, indent='')};",
                *out_data]
        if model.family == "rbf":
            data.append(f"static const double {p}_bias[{n_out}] = {c_array(sub['bias'])};")
        grnn = model.family == "grnn"
        body = [f"    const double neg_bb = {c_double(-(b * b))};",
                f"    double u[{n_in}], acc[{n_out}];",
                "    double den = 0.0, best = HUGE_VAL;" if grnn else "",
                "    int i, j, k, nearest = 0;" if grnn else "    int i, j, k;",
                *in_body,
                f"    for (k = 0; k < {n_out}; ++k) acc[k] = 0.0;",
                f"    for (j = 0; j < {n_neurons}; ++j) {{",
                "        double d2 = 0.0, a;",
                f"        for (i = 0; i < {n_in}; ++i) {{",
                f"            const double t = u[i] - {p}_c[j][i];",
                "            d2 += t * t;",
                "        }",
                *(["        if (d2 < best) { best = d2; nearest = j; }"] if grnn else []),
                "        a = neg_bb * d2 < -745.2 ? 0.0 : exp(neg_bb * d2);",
                *(["        den += a;"] if grnn else []),
                f"        for (k = 0; k < {n_out}; ++k) acc[k] += a * {p}_t[j][k];",
                "    }"]
        if grnn:
            body += [f"    for (k = 0; k < {n_out}; ++k)",
                     f"        acc[k] = den < {DBL_MIN_C} ? {p}_t[nearest][k] : acc[k] / den;"]
        else:
            body += [f"    for (k = 0; k < {n_out}; ++k) acc[k] += {p}_bias[k];"]
        body += out_body
        what = (f"rbf network, {n_neurons} Gaussian neurons" if not grnn
                else f"grnn, {n_neurons} pattern neurons") + f", spread {sub['spread']:g}"
        parts.append(f"/* group {g + 1}: {what}, {n_in} inputs, {n_out} outputs */\n" + "\n".join(data))
        parts.append(f"static void {p}(const double *x, double *y)\n{{\n"
                     + "\n".join(line for line in body if line) + "\n}\n")
        calls.append(f"    {p}(x, y);")
    parts.append(f"static void {name}(const double *x, double *y)\n{{\n" + "\n".join(calls) + "\n}\n")
    return "\n".join(parts)

"""C rule evaluation of the fuzzy families (ANFIS, Fuzzy-GA) for the C export (export/c.py).

Each generator returns C defining ``static void NAME(const double *x, double *y)``
that maps the input features to every flattened J† element, evaluating each fuzzy
system with the same operations in the same order as the Python code
(ikpipe.models.anfis / fuzzy_ga), so the export verifies to float64 round-off:

- input normalisation ``u = 2(x − x_min)/(x_max − x_min) − 1`` per group (preprocessing.mapminmax);
- ANFIS grid: triangular memberships, rules in ascending index (first input slowest)
  over the fired MF ranges, product AND, Σw, then Σ (w/Σw)·f_r with f_r = p_r·[u, 1];
  ANFIS cluster: log Gaussian strengths, shifted by their maximum, softmax, Σ w̄ f;
- Fuzzy-GA: the two fired triangles per input (Ruspini partition) and the 2^d corner
  rules of the rule table, weighted average;
- output ``y = (y_n + 1)(y_max − y_min)/2 + y_min`` (preprocessing.mapminmax_reverse).
"""

from __future__ import annotations

import math

import numpy as np

from ..models.fuzzy_ga import FuzzyGA
from .cbuild import c_array, mapminmax_c, mapminmax_reverse_c


def _assemble(name: str, helpers: str, groups: list[tuple[list[str], str]]) -> str:
    parts, calls = [helpers], []
    for g, (data, function) in enumerate(groups):
        parts.append("\n".join(data))
        parts.append(function)
        calls.append(f"    {name}_g{g}(x, y);")
    parts.append(f"static void {name}(const double *x, double *y)\n{{\n" + "\n".join(calls) + "\n}\n")
    return "\n".join(parts)


def _function(p: str, n_in: int, n_sys: int, lines: list[str]) -> str:
    return (f"static void {p}(const double *x, double *y)\n{{\n    double u[{n_in}], v[{n_sys}];\n    int i, j;\n"
            + "\n".join(lines) + "\n}\n")


def _anfis_shared_c(name: str, n_in: int, max_m: int, max_r: int) -> str:
    """The size macros and the linear consequent every ANFIS system's C uses."""
    return f"""
#define {name.upper()}_MAX_MF {max_m}
#define {name.upper()}_MAX_RULES {max_r}

/* linear consequent f = p . [u, 1] */
static double {name}_linear(const double *u, const double *p)
{{
    double f = 0.0;
    int i;
    for (i = 0; i < {n_in}; ++i)
        f += u[i] * p[i];
    return f + p[{n_in}];
}}

"""


def _anfis_grid_c(name: str, n_in: int) -> str:
    """C of a grid system: triangular MFs, the fired rules by an odometer over each input's range."""
    return f"""
/* triangular MF [a, b, c] as ikpipe.models.anfis_system.trimf */
static double {name}_trimf(double x, const double *p)
{{
    const double left = p[1] > p[0] ? (x - p[0]) / (p[1] - p[0]) : (x >= p[1] ? 1.0 : 0.0);
    const double right = p[2] > p[1] ? (p[2] - x) / (p[2] - p[1]) : (x <= p[1] ? 1.0 : 0.0);
    const double m = left < right ? left : right;
    return m > 0.0 ? m : 0.0;
}}

/* grid system: mf[i][m][3] (n_mfs[i] per input), cons[rule][{n_in} + 1], first input slowest */
static double {name}_grid(const double *u, const int *n_mfs, const double *mf, const double *cons)
{{
    double mu[{n_in}][{name.upper()}_MAX_MF];
    int lo[{n_in}], hi[{n_in}], k[{n_in}];
    double s = 0.0, out = 0.0;
    int i, m, pass;
    for (i = 0; i < {n_in}; ++i) {{
        lo[i] = n_mfs[i];
        hi[i] = -1;
        for (m = 0; m < n_mfs[i]; ++m) {{
            mu[i][m] = {name}_trimf(u[i], mf + (i * {name.upper()}_MAX_MF + m) * 3);
            if (mu[i][m] > 0.0) {{
                if (m < lo[i]) lo[i] = m;
                hi[i] = m;
            }}
        }}
        if (hi[i] < 0)
            return 0.0;   /* no rule fires: the middle of the output range */
    }}
    for (pass = 0; pass < 2; ++pass) {{   /* pass 0: sum of strengths; pass 1: weighted average */
        for (i = 0; i < {n_in}; ++i)
            k[i] = lo[i];
        for (;;) {{
            double w = mu[0][k[0]];
            int rule = k[0];
            for (i = 1; i < {n_in}; ++i) {{
                w *= mu[i][k[i]];
                rule = rule * n_mfs[i] + k[i];
            }}
            if (w != 0.0) {{
                if (pass == 0)
                    s += w;
                else
                    out += w / s * {name}_linear(u, cons + rule * ({n_in} + 1));
            }}
            for (i = {n_in} - 1; i >= 0; --i) {{   /* odometer over the fired ranges */
                if (++k[i] <= hi[i])
                    break;
                k[i] = lo[i];
            }}
            if (i < 0)
                break;
        }}
    }}
    return out;
}}

"""


def _anfis_cluster_c(name: str, n_in: int) -> str:
    """C of a cluster system: Gaussian MFs, the softmax of the rules' log strengths."""
    return f"""
/* cluster system: Gaussian MFs centre[r][i], sigma[r][i]; softmax of the log strengths */
static double {name}_cluster(const double *u, int n_rules, const double *centre, const double *sigma,
                             const double *cons)
{{
    double logw[{name.upper()}_MAX_RULES];
    double top = -HUGE_VAL, s = 0.0, out = 0.0;
    int r, i;
    for (r = 0; r < n_rules; ++r) {{
        double acc = 0.0;
        for (i = 0; i < {n_in}; ++i) {{
            const double z = (u[i] - centre[r * {n_in} + i]) / sigma[r * {n_in} + i];
            acc += z * z;
        }}
        logw[r] = -0.5 * acc;
        if (logw[r] > top) top = logw[r];
    }}
    for (r = 0; r < n_rules; ++r) {{
        logw[r] = exp(logw[r] - top);
        s += logw[r];
    }}
    for (r = 0; r < n_rules; ++r)
        out += logw[r] / s * {name}_linear(u, cons + r * ({n_in} + 1));
    return out;
}}
"""


def anfis_c_source(model, name: str) -> str:
    """C for an ``anfis`` model (thesis §5.2.1): one function per group, one system per output."""
    n_in = len(model.submodels_[0]["x_min"])
    max_m = max((max(s["n_mfs"]) for s in model.submodels_ if s["partition"] == "grid"), default=1)
    max_r = max(np.asarray(s["consequents"]).shape[1] for s in model.submodels_)
    kinds = {s["partition"] for s in model.submodels_}
    helpers = _anfis_shared_c(name, n_in, max_m, max_r)
    helpers += (_anfis_grid_c(name, n_in) if "grid" in kinds else "") + (
        _anfis_cluster_c(name, n_in) if "cluster" in kinds else "")
    groups = []
    for g, sub in enumerate(model.submodels_):
        p = f"{name}_g{g}"
        data, body = mapminmax_c(p, sub, "i")
        cons = np.asarray(sub["consequents"], np.float64)
        n_sys, n_rules = cons.shape[0], cons.shape[1]
        data.append(f"static const double {p}_cons[{n_sys}][{n_rules * (n_in + 1)}] = "
                    f"{c_array(cons.reshape(n_sys, -1))};")
        if sub["partition"] == "grid":
            premise = np.asarray(sub["premise"], np.float64)
            padded = np.zeros((n_sys, n_in, max_m, 3))
            padded[:, :, : premise.shape[2]] = np.nan_to_num(premise)   # NaN rows: MFs an input lacks
            data.append(f"static const int {p}_n_mfs[{n_in}] = {{{', '.join(str(int(m)) for m in sub['n_mfs'])}}};")
            data.append(f"static const double {p}_mf[{n_sys}][{n_in * max_m * 3}] = "
                        f"{c_array(padded.reshape(n_sys, -1))};")
            call = f"{name}_grid(u, {p}_n_mfs, {p}_mf[j], {p}_cons[j])"
        else:
            centres = np.asarray(sub["centres"], np.float64).reshape(n_sys, -1)
            sigmas = np.asarray(sub["sigmas"], np.float64).reshape(n_sys, -1)
            data.append(f"static const double {p}_centre[{n_sys}][{centres.shape[1]}] = {c_array(centres)};")
            data.append(f"static const double {p}_sigma[{n_sys}][{sigmas.shape[1]}] = {c_array(sigmas)};")
            call = f"{name}_cluster(u, {n_rules}, {p}_centre[j], {p}_sigma[j], {p}_cons[j])"
        out_data, out_body = mapminmax_reverse_c(p, sub, "j", "v")
        body += [f"    for (j = 0; j < {n_sys}; ++j)", f"        v[j] = {call};"] + out_body
        groups.append((data + out_data, _function(p, n_in, n_sys, body)))
    return _assemble(name, helpers, groups)


def fuzzy_ga_c_source(model, name: str) -> str:
    """C for a ``fuzzy_ga`` model (thesis §5.2.2): MF centres and rule table per system."""
    n_in = len(model.submodels_[0]["x_min"])
    helpers = f"""
/* Ruspini triangles over ascending centres c[0..n-1]: fired segment j and the upper weight */
static int {name}_segment(double x, const double *c, int n, double *lam)
{{
    int j = 0;
    double t;
    while (j < n - 2 && c[j + 1] <= x)
        ++j;
    t = (x - c[j]) / (c[j + 1] - c[j]);
    *lam = t < 0.0 ? 0.0 : (t > 1.0 ? 1.0 : t);
    return j;
}}

/* one system: centres of input i at c + offset[i] (n[i] of them), rule table (first input slowest) */
static double {name}_system(const double *u, const int *n, const int *offset, const double *c,
                            const double *table)
{{
    int seg[{n_in}], stride[{n_in}], corner, i;
    double lam[{n_in}], out = 0.0;
    for (i = 0; i < {n_in}; ++i)
        seg[i] = {name}_segment(u[i], c + offset[i], n[i], &lam[i]);
    stride[{n_in} - 1] = 1;
    for (i = {n_in} - 2; i >= 0; --i)
        stride[i] = stride[i + 1] * n[i + 1];
    for (corner = 0; corner < (1 << {n_in}); ++corner) {{
        int rule = 0;
        double w = 1.0;
        for (i = 0; i < {n_in}; ++i) {{
            const int upper = (corner >> ({n_in} - 1 - i)) & 1;
            rule += (seg[i] + upper) * stride[i];
            w = i == 0 ? (upper ? lam[0] : 1.0 - lam[0]) : w * (upper ? lam[i] : 1.0 - lam[i]);
        }}
        out += w * table[rule];
    }}
    return out;
}}
"""
    groups = []
    for g, sub in enumerate(model.submodels_):
        p = f"{name}_g{g}"
        data, body = mapminmax_c(p, sub, "i")
        systems = FuzzyGA.systems(sub, n_in)
        calls = []
        for k, (centres, table) in enumerate(systems):
            sizes = [len(c) for c in centres]
            offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]])
            q = f"{p}_s{k}"
            data += [f"static const int {q}_n[{n_in}] = {{{', '.join(map(str, sizes))}}};",
                     f"static const int {q}_offset[{n_in}] = {{{', '.join(str(int(o)) for o in offsets)}}};",
                     f"static const double {q}_c[{sum(sizes)}] = {c_array(np.concatenate(centres))};",
                     f"static const double {q}_table[{math.prod(sizes)}] = {c_array(table.ravel())};"]
            calls.append(f"    v[{k}] = {name}_system(u, {q}_n, {q}_offset, {q}_c, {q}_table);")
        out_data, out_body = mapminmax_reverse_c(p, sub, "j", "v")
        groups.append((data + out_data, _function(p, n_in, len(systems), body + calls + out_body)))
    return _assemble(name, helpers, groups)

"""The conventional path as C: forward kinematics, geometric Jacobian and the DLS
pseudo-inverse, generated as straight-line code specialised to one robot's DH table.

J† = Jᵀ(JJᵀ + λ²I)⁻¹ (thesis §2.5.3, eq. 2.24), or (JᵀJ + λ²I)⁻¹Jᵀ when the arm
has fewer joints than task rows, solved by a Cholesky factorisation of the
smaller Gram matrix, exactly as :func:`ikpipe.kinematics.dls` does. The frames
follow eq. 2.6-2.8 and the Jacobian eqs. 2.11-2.12 with the same operation order
as :class:`ikpipe.kinematics.Robot`, so C and Python agree to rounding.

Specialisation: every loop (joints, cross products, Gram matrix, Cholesky,
triangular solves) is unrolled; constants are folded — the base frame is the
identity, cos/sin of the constant DH twists are literals, and terms that are
0 or ±1 times something are dropped or become plain (negated) copies, which is
exact in IEEE arithmetic. Values no output depends on (e.g. a last joint that
only rolls the tool about the Jacobian's reference point) are not computed.

The exact DLS is valid everywhere, so its ``PREFIX_pinv`` returns status 0 always.
The same symbolic forward kinematics generates the region guard of learned models
(:func:`region_status_c`).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from ..kinematics import Robot, check_damping, folded_cos_sin, singular_values
from ..region import Region
from .cbuild import EXACT_STATUS, CExport, c_double, check_prefix, header, interface_source, run_harness
from .verify import (C_TOLERANCE, N_VERIFY, Check, check, configurations, pinv_element_name, status_check,
                     step_reference)


@dataclass(frozen=True)
class Sym:
    """A scalar during generation: a known constant (``const``) or a C expression.

    ``atom`` marks an expression cheap enough to repeat (an identifier, possibly
    negated); anything else is bound to a C variable before it is reused.
    """

    const: float | None = None
    expr: str = ""
    atom: bool = True

    def is_const(self, value: float | None = None) -> bool:
        return self.const is not None and (value is None or self.const == value)

    def c(self) -> str:
        """C text usable as an operand (parenthesised unless atomic)."""
        if self.const is not None:
            return f"({c_double(self.const)})" if self.const < 0 else c_double(self.const)
        return self.expr if self.atom else f"({self.expr})"


def const(value: float) -> Sym:
    return Sym(const=float(value))


def neg(a: Sym) -> Sym:
    if a.is_const():
        return const(-a.const)
    if a.atom and a.expr.startswith("-"):
        return Sym(expr=a.expr[1:])
    return Sym(expr=f"-{a.c()}", atom=a.atom)


def add(a: Sym, b: Sym) -> Sym:
    if a.is_const(0.0):
        return b
    if b.is_const(0.0):
        return a
    if a.is_const() and b.is_const():
        return const(a.const + b.const)
    return Sym(expr=f"{a.c()} + {b.c()}", atom=False)


def sub(a: Sym, b: Sym) -> Sym:
    if b.is_const(0.0):
        return a
    if a.is_const(0.0):
        return neg(b)
    if a.is_const() and b.is_const():
        return const(a.const - b.const)
    return Sym(expr=f"{a.c()} - {b.c()}", atom=False)


def mul(a: Sym, b: Sym) -> Sym:
    for x, y in ((a, b), (b, a)):
        if x.is_const(0.0):
            return const(0.0)
        if x.is_const(1.0):
            return y
        if x.is_const(-1.0):
            return neg(y)
    if a.is_const() and b.is_const():
        return const(a.const * b.const)
    return Sym(expr=f"{a.c()} * {b.c()}", atom=False)


def dot(pairs) -> Sym:
    """Σ aᵢ·bᵢ summed left to right (the order numpy's einsum uses over a short axis)."""
    acc = const(0.0)
    for a, b in pairs:
        acc = add(acc, mul(a, b))
    return acc


class Program:
    """Straight-line C statements with dead-code removal of unused variables."""

    def __init__(self):
        self.lines: list[tuple[str | None, str]] = []  # (defined variable or None, statement)
        self.bound: dict[str, str] = {}                # expression → variable holding it (CSE)

    def let(self, name: str, value: Sym) -> Sym:
        """Bind a non-trivial value to ``const double name`` (or to the variable that already
        holds the same expression); constants and atoms pass through."""
        if value.is_const() or value.atom:
            return value
        if value.expr not in self.bound:
            self.bound[value.expr] = name
            self.lines.append((name, f"const double {name} = {value.expr};"))
        return Sym(expr=self.bound[value.expr])

    def call(self, name: str, fn: str, arg: str) -> Sym:
        return self.let(name, Sym(expr=f"{fn}({arg})", atom=False))

    def store(self, statement: str) -> None:
        self.lines.append((None, statement))

    def body(self, indent: str = "    ") -> str:
        """Statements that outputs (``store``) depend on, in order."""
        live: set[str] = set()
        keep = []
        for name, text in reversed(self.lines):
            if name is None or name in live:
                rhs = text.split("=", 1)[1] if name else text
                live.update(re.findall(r"[A-Za-z_][A-Za-z0-9_]*", rhs))
                keep.append(text)
        return "\n".join(indent + text for text in reversed(keep))


def _chain(robot: Robot, prog: Program):
    """Frames as Sym: rot[k][row][col] (columns = frame axes in base coordinates), pos[k][row]."""
    base = robot.base.tolist()           # the identity for a DH robot file without a base transform
    rot, pos = [[[const(base[r][c]) for c in range(3)] for r in range(3)]], [[const(base[r][3]) for r in range(3)]]
    for i, joint in enumerate(robot.joints):
        k = i + 1
        if joint.revolute:
            arg = f"q[{i}] + {c_double(joint.offset)}" if joint.offset else f"q[{i}]"
            ct, st = prog.call(f"c{k}", "cos", arg), prog.call(f"s{k}", "sin", arg)
            d = const(joint.d)
        else:
            ct, st = (const(v) for v in folded_cos_sin(joint.theta))
            d = Sym(expr=f"q[{i}]") if not joint.offset else prog.let(
                f"d{k}", add(Sym(expr=f"q[{i}]"), const(joint.offset)))
        ca, sa = (const(v) for v in folded_cos_sin(joint.alpha))
        prev = rot[i]
        x_prev, y_prev, z_prev = ([prev[r][c] for r in range(3)] for c in range(3))
        # Same operation order as Robot._chain_soa: R_prev · Rz(θ) · Rx(α) column by column.
        x_new = [prog.let(f"x{k}_{r}", add(mul(ct, x_prev[r]), mul(st, y_prev[r]))) for r in range(3)]
        u = [prog.let(f"u{k}_{r}", sub(mul(ct, y_prev[r]), mul(st, x_prev[r]))) for r in range(3)]
        y_new = [prog.let(f"y{k}_{r}", add(mul(ca, u[r]), mul(sa, z_prev[r]))) for r in range(3)]
        z_new = [prog.let(f"z{k}_{r}", sub(mul(ca, z_prev[r]), mul(sa, u[r]))) for r in range(3)]
        p_new = [add(add(pos[i][r], mul(const(joint.a), x_new[r])), mul(d, z_prev[r])) for r in range(3)]
        rot.append([[x_new[r], y_new[r], z_new[r]] for r in range(3)])
        pos.append([prog.let(f"p{k}_{r}", p_new[r]) for r in range(3)])
    if not np.array_equal(robot.tool, np.eye(4)):
        # the tool frame replaces frame n, in Robot._chain_soa's order
        tool = robot.tool.tolist()
        last, tip = rot[-1], list(pos[-1])
        axes = [[last[r][c] for r in range(3)] for c in range(3)]
        new_axes = []
        for c in range(3):
            new_axes.append([prog.let(f"t{c}_{r}", add(add(mul(axes[0][r], const(tool[0][c])),
                                                           mul(axes[1][r], const(tool[1][c]))),
                                                       mul(axes[2][r], const(tool[2][c])))) for r in range(3)])
            if tool[c][3]:
                tip = [add(tip[r], mul(axes[c][r], const(tool[c][3]))) for r in range(3)]
        rot[-1] = [[new_axes[c][r] for c in range(3)] for r in range(3)]
        pos[-1] = [prog.let(f"tp_{r}", tip[r]) for r in range(3)]
    return rot, pos


def _jacobian(robot: Robot, prog: Program, rot, pos) -> list[list[Sym]]:
    """Task rows of the geometric Jacobian (eqs. 2.11-2.12): jac[row][joint]."""
    tip = pos[-1]
    full = [[const(0.0)] * robot.dof for _ in range(6)]
    for i, joint in enumerate(robot.joints):
        z = [rot[i][r][2] for r in range(3)]
        if joint.revolute:
            r = [prog.let(f"r{i}_{a}", sub(tip[a], pos[i][a])) for a in range(3)]
            full[0][i] = sub(mul(z[1], r[2]), mul(z[2], r[1]))
            full[1][i] = sub(mul(z[2], r[0]), mul(z[0], r[2]))
            full[2][i] = sub(mul(z[0], r[1]), mul(z[1], r[0]))
            full[3][i], full[4][i], full[5][i] = z
        else:
            full[0][i], full[1][i], full[2][i] = z
    return [[prog.let(f"J{m}_{i}", full[row][i]) for i in range(robot.dof)]
            for m, row in enumerate(robot.task_index)]


def jacobian_c(robot: Robot, out: str = "x") -> str:
    """Straight-line C filling ``out[m*dof + i]`` with the task-row Jacobian J[m][i] of
    ``robot`` at ``q`` (the "jacobian" input features of a learned model, thesis Figure 5-4),
    in the operation order of Robot.jacobian."""
    prog = Program()
    rot, pos = _chain(robot, prog)
    jac = _jacobian(robot, prog, rot, pos)
    for m, row in enumerate(jac):
        for i, value in enumerate(row):
            prog.store(f"{out}[{m * robot.dof + i}] = {value.c()};")
    return prog.body()


def _condition(lhs: Sym, op: str, rhs: float) -> str | bool:
    """C text of ``lhs op rhs`` (op ``<=`` or ``>=``), or its value when ``lhs`` is a constant."""
    if lhs.is_const():
        return bool(lhs.const <= rhs if op == "<=" else lhs.const >= rhs)
    return f"{lhs.c()} {op} {c_double(rhs)}"


def _task_conditions(robot: Robot, region: Region, prog: Program) -> list[str | bool]:
    """Conditions (C text, or constant bools) whose conjunction is Region.task_inside at ``q``,
    in its operation order: offset = TCP − reference TCP; offset·offset ≤ radius²; box
    bounds; tool z · reference tool z ≥ cos(cone)."""
    ref = region.reference_pose(robot)
    rot, pos = _chain(robot, prog)
    offset = [prog.let(f"off{r}", sub(pos[-1][r], const(ref[r, 3]))) for r in range(3)]
    out: list[str | bool] = []
    if region.radius is not None:
        dist2 = prog.let("dist2", dot((o, o) for o in offset))
        out.append(_condition(dist2, "<=", region.radius ** 2))
    if region.box is not None:
        for r in range(3):
            out += [_condition(offset[r], ">=", region.box[r, 0]), _condition(offset[r], "<=", region.box[r, 1])]
    if region.cone is not None:
        axis = prog.let("axis_dot", dot((rot[-1][r][2], const(ref[r, 2])) for r in range(3)))
        out.append(_condition(axis, ">=", math.cos(region.cone)))
    return out


def region_status_c(robot: Robot, region: Region, name: str, up: str) -> tuple[str, str]:
    """Region.status as straight-line C: (definition of ``static int NAME(const double q[UP_DOF])``
    or "", and the C expression of the status at ``q``: a call of NAME, or a constant when no
    check depends on q).

    Joint box: ``q[i] < lower`` or ``> upper`` (finite bounds, continuous joints skipped) sets
    UP_OUTSIDE_JOINT_BOX; task region: the negated conjunction of :func:`_task_conditions`
    (so NaN poses count as outside, as in Python) sets UP_OUTSIDE_TASK_REGION.
    """
    joint = [f"q[{i}] {op} {c_double(bound)}"
             for i in range(robot.dof) if not robot.continuous[i]
             for op, bound in (("<", region.joint_lower[i]), (">", region.joint_upper[i])) if math.isfinite(bound)]
    prog = Program()
    task = _task_conditions(robot, region, prog) if region.has_task_region else []
    if False in task:                           # outside whatever q is
        task, always = [], f"{up}_OUTSIDE_TASK_REGION"
    else:
        task, always = [t for t in task if t is not True], "0"
    if not joint and not task:
        return "", always
    prog.store(f"int status = {always};")
    if joint:
        prog.store("if (" + " ||\n        ".join(joint) + f")\n        status |= {up}_OUTSIDE_JOINT_BOX;")
    if task:
        prog.store("if (!(" + " &&\n          ".join(task) + f"))\n        status |= {up}_OUTSIDE_TASK_REGION;")
    prog.store("return status;")
    source = (f"/* status of q in the working region (ikpipe.region.Region.status) */\n"
              f"static int {name}(const double q[{up}_DOF])\n{{\n{prog.body()}\n}}\n")
    return source, f"{name}(q)"


def _cholesky_solve(prog: Program, gram, rhs) -> list[list[Sym]]:
    """Solve G X = B (G k×k SPD, lower triangle; B k×r) as kinematics.soa.cholesky_solve_soa does."""
    k, r = len(gram), len(rhs[0])
    low = [[None] * k for _ in range(k)]
    inv = [None] * k
    for j in range(k):
        pivot = sub(gram[j][j], dot((low[j][t], low[j][t]) for t in range(j))) if j else gram[j][j]
        pv = prog.let(f"piv{j}", pivot)
        low[j][j] = prog.call(f"L{j}_{j}", "sqrt", pv.expr if not pv.is_const() else pv.c())
        inv[j] = prog.let(f"iL{j}", Sym(expr=f"1.0 / {low[j][j].expr}", atom=False))
        for i in range(j + 1, k):
            acc = sub(gram[i][j], dot((low[i][t], low[j][t]) for t in range(j))) if j else gram[i][j]
            low[i][j] = prog.let(f"L{i}_{j}", mul(acc, inv[j]))
    y = [[None] * r for _ in range(k)]
    for i in range(k):
        for c in range(r):
            acc = sub(rhs[i][c], dot((low[i][t], y[t][c]) for t in range(i))) if i else rhs[i][c]
            y[i][c] = prog.let(f"Y{i}_{c}", mul(acc, inv[i]))
    x = [[None] * r for _ in range(k)]
    for i in reversed(range(k)):
        for c in range(r):
            acc = sub(y[i][c], dot((low[t][i], x[t][c]) for t in range(i + 1, k))) if i < k - 1 else y[i][c]
            x[i][c] = prog.let(f"X{i}_{c}", mul(acc, inv[i]))
    return x


def generate(robot: Robot, damping: float, prefix: str = "ikpipe") -> CExport:
    """C module computing the exact DLS J† of ``robot`` with damping λ (length unit of the robot)."""
    check_damping(damping)
    check_prefix(prefix)
    prog = Program()
    rot, pos = _chain(robot, prog)
    jac = _jacobian(robot, prog, rot, pos)
    m, n = robot.task_dim, robot.dof
    lam2 = const(float(damping) ** 2)
    if m <= n:  # (JJᵀ + λ²I) X = J, J† = Xᵀ
        a = jac
    else:       # (JᵀJ + λ²I) J† = Jᵀ
        a = [[jac[row][i] for row in range(m)] for i in range(n)]
    gram = [[None] * len(a) for _ in a]
    for i in range(len(a)):
        for j in range(i + 1):
            g = dot((a[i][t], a[j][t]) for t in range(len(a[0])))
            gram[i][j] = prog.let(f"G{i}_{j}", add(g, lam2) if i == j else g)
    x = _cholesky_solve(prog, gram, a)
    for r in range(n):
        for c in range(m):
            value = x[c][r] if m <= n else x[r][c]
            prog.store(f"pinv[{r * m + c}] = {value.c()};")
    up = prefix.upper()
    source = f"""/* {prefix}.c: damped-least-squares J-dagger of {robot.name} (lambda = {c_double(damping)}),
 * J-dagger = J^T (J J^T + lambda^2 I)^-1 by Cholesky (thesis eq. 2.24), straight-line code
 * specialised to the robot's DH table. Generated by ikpipe; do not edit. */
#include <math.h>
#include "{prefix}.h"

int {prefix}_pinv(const double q[{up}_DOF], double pinv[{up}_DOF * {up}_TASK])
{{
{prog.body()}
    return 0;   /* exact everywhere: no region to leave */
}}
{interface_source(prefix)}"""
    hdr = header(prefix, n, m, f"exact DLS J-dagger of {robot.name}, task {' '.join(robot.task)}, "
                              f"lambda = {c_double(damping)} {robot.length_unit}", EXACT_STATUS)
    return CExport(prefix, n, m, {f"{prefix}.c": source, f"{prefix}.h": hdr})


def allowed_error(robot: Robot, q: np.ndarray, damping: float) -> np.ndarray:
    """Per-configuration allowed error of C against Python: max(C_TOLERANCE, κ·ε), ``(N,)``.

    κ = (σ_max² + λ²)/(σ_min² + λ²) is the condition number of the Gram matrix
    being factorised and ε = 2⁻⁵² the float64 unit roundoff: two correct float64
    solvers whose roundings differ by one ulp (numpy's einsum may fuse a multiply-add
    where C does not) disagree by up to about κ·ε (measured: titan2 with λ = 0.01 has
    κ up to 5e7, and C and Python both lie ~1.6e-11 from a long-double DLS of the
    same Jacobian). A wrong coefficient or index gives errors of order 1.
    """
    sigma = singular_values(robot.jacobian(q))
    lam2 = float(damping) ** 2
    kappa = (sigma[:, 0] ** 2 + lam2) / (sigma[:, -1] ** 2 + lam2)
    return np.maximum(C_TOLERANCE, kappa * np.finfo(np.float64).eps)


def verify(export: CExport, robot: Robot, damping: float, n: int = N_VERIFY, seed: int = 0,
           dt: float = 0.01) -> list[Check]:
    """Compile and run ``export`` on ``n`` seeded configurations; compare with Robot.dls.

    Raises VerificationError where C and Python differ by more than
    :func:`allowed_error`, or where the C returns a non-zero status.
    """
    q = configurations(robot, n, seed)
    xdot = np.random.default_rng(seed + 1).uniform(-1.0, 1.0, (len(q), robot.task_dim))
    pinv_c, q_next_c, status_c = run_harness(export, q, xdot, dt)
    pinv_py = robot.dls(q, damping).reshape(len(q), -1)
    allowed = allowed_error(robot, q, damping)
    note = "allowed error max(1e-12, cond(Gram)·eps) per configuration"
    return [check("C dls pinv", pinv_c, pinv_py, C_TOLERANCE, q, pinv_element_name(robot.task_dim), allowed, note),
            check("C dls step", q_next_c, step_reference(q, pinv_py, xdot, dt), C_TOLERANCE, q,
                  lambda e: f"q[{e}] after one step", allowed, note),
            status_check("C dls status", status_c, np.zeros(len(q), np.int64), q)]

"""What every C export shares: the interface (header, ``*_step``, ``*_pinv_batch``), exact double
literals, and building and running a verification harness with the system ``cc``.

The interface (thesis §6.4.3, Figure 6-24 steps 3-5)::

    int PREFIX_pinv(const double q[DOF], double pinv[DOF*TASK]);   /* step 3: J†(q) */
    int PREFIX_step(double q[DOF], const double xdot[TASK], double dt);
                                          /* steps 4-5: θ̇ = J†·ẋ, q ← q + θ̇·dt */
    int PREFIX_pinv_batch(int n, const double *q, double *pinv);
                                          /* n configurations (n, DOF) → J† (n, DOF*TASK) */
    #define PREFIX_OUTSIDE_JOINT_BOX 1
    #define PREFIX_OUTSIDE_TASK_REGION 2

``pinv`` is J† row-major, ``pinv[r*TASK + c]`` = J†[r][c] (row r = joint,
column c = task row), the layout models predict; ``PREFIX_pinv_batch`` writes the
same values as n calls of ``PREFIX_pinv``, one J† after the other, and returns the OR
of their statuses. The other two return the status of q (``PREFIX_step``: of q before
the step): for a learned model 0 inside the
working region it was trained on, else the OR of the two bits
(:meth:`ikpipe.region.Region.status`); J† is computed and written either way. The
exact DLS returns 0 always.
"""

from __future__ import annotations

import math
import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import __version__
from ..errors import IkpipeError
from ..fileio import write_text_atomic
from ..region import OUTSIDE_JOINT_BOX, OUTSIDE_TASK_REGION
from .verify import VerificationError

CFLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic")
"""Flags the exported C must compile cleanly with."""


@dataclass(frozen=True)
class CExport:
    """A generated C module: ``files`` maps file name → text (one .c and one .h)."""

    prefix: str
    dof: int
    task: int
    files: dict[str, str]

    def write(self, folder: Path) -> list[Path]:
        """Write every file atomically into ``folder``; returns the paths."""
        paths = []
        for name, text in self.files.items():
            write_text_atomic(Path(folder) / name, text)
            paths.append(Path(folder) / name)
        return paths


def check_prefix(prefix: str) -> str:
    """A C identifier prefix for the exported functions and macros."""
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", prefix or ""):
        raise IkpipeError(f"C prefix {prefix!r} is not a C identifier; use letters, digits and _")
    return prefix


def c_double(value: float) -> str:
    """A C double literal that reads back as exactly ``value`` ('%.17g' round-trips)."""
    value = float(value)
    if not math.isfinite(value):
        raise IkpipeError(f"cannot export the non-finite value {value!r}; the model is damaged, retrain it")
    text = "%.17g" % value
    return text if any(ch in text for ch in ".e") else text + ".0"


def c_array(values, per_line: int = 4, indent: str = "    ") -> str:
    """Initialiser body ``{...}`` of exact literals for a 1-D sequence (nested braces for 2-D)."""
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim == 2:
        rows = ",\n".join(f"{indent}{{{', '.join(c_double(v) for v in row)}}}" for row in arr)
        return "{\n" + rows + "\n}"
    flat = [c_double(v) for v in arr.ravel()]
    lines = [", ".join(flat[i:i + per_line]) for i in range(0, len(flat), per_line)]
    return "{\n" + ",\n".join(indent + line for line in lines) + "\n}"


def mapminmax_c(p: str, sub: dict, index: str) -> tuple[list[str], list[str]]:
    """Static data ``P_x_min``, ``P_x_range`` and the loop over the int ``index`` computing a
    group's regressor input ``u[] = 2(x[] − x_min)/(x_max − x_min) − 1`` (models.preprocessing.mapminmax,
    same operations in the same order) from the features ``x[]``."""
    n_in = len(sub["x_min"])
    x_range = np.asarray(sub["x_max"], np.float64) - np.asarray(sub["x_min"], np.float64)
    data = [f"static const double {p}_x_min[{n_in}] = {c_array(sub['x_min'])};",
            f"static const double {p}_x_range[{n_in}] = {c_array(x_range)};"]
    body = [f"    for ({index} = 0; {index} < {n_in}; ++{index})",
            f"        u[{index}] = 2.0 * (x[{index}] - {p}_x_min[{index}]) / {p}_x_range[{index}] - 1.0;"]
    return data, body


def mapminmax_reverse_c(p: str, sub: dict, index: str, src: str) -> tuple[list[str], list[str]]:
    """Static data ``P_y_min``, ``P_y_half``, ``P_out`` and the loop over the int ``index``
    scattering a group's regressor outputs ``src[]`` into J† ``y[]`` as
    ``(src + 1)·(y_max − y_min)/2 + y_min`` (models.preprocessing.mapminmax_reverse; the halving is
    exact, so multiplying by the stored half rounds as Python does)."""
    outputs = [int(e) for e in sub["outputs"]]
    n = len(outputs)
    y_half = (np.asarray(sub["y_max"], np.float64) - np.asarray(sub["y_min"], np.float64)) / 2.0
    data = [f"static const double {p}_y_min[{n}] = {c_array(sub['y_min'])};",
            f"static const double {p}_y_half[{n}] = {c_array(y_half)};",
            f"static const int {p}_out[{n}] = {{{', '.join(map(str, outputs))}}};"]
    body = [f"    for ({index} = 0; {index} < {n}; ++{index})",
            f"        y[{p}_out[{index}]] = ({src}[{index}] + 1.0) * {p}_y_half[{index}] + {p}_y_min[{index}];"]
    return data, body


LEARNED_STATUS = """A learned J-dagger is trusted only where it was trained. The status is 0 when q
 * lies inside the model's working region, else the OR of the bits below; J-dagger is
 * computed and written in every case. A controller must treat a non-zero status as
 * "the learned J-dagger is extrapolating" (e.g. stop, or switch to an exact solver)."""

EXACT_STATUS = """The exact DLS is exact everywhere: the status is always 0 (the bits below are
 * defined so that a controller compiles against a learned or an exact module alike)."""


def header(prefix: str, dof: int, task: int, what: str, status: str = LEARNED_STATUS) -> str:
    """The header of an exported module (interface of the module docstring); ``status``
    says when the functions return a non-zero status (LEARNED_STATUS or EXACT_STATUS)."""
    up = prefix.upper()
    return f"""/* {prefix}.h: {what}.
 * Generated by ikpipe {__version__}; do not edit. C99, no dependencies beyond <math.h>,
 * no allocation, no mutable state: both functions are reentrant.
 * Thesis section 6.4.3, Figure 6-24 steps 3-5. */
#ifndef {up}_H
#define {up}_H

#define {up}_DOF {dof}
#define {up}_TASK {task}

/* Status returned by {prefix}_pinv and {prefix}_step.
 * {status}
 * {up}_OUTSIDE_JOINT_BOX: a joint (other than a continuous one) outside the region's joint box;
 * {up}_OUTSIDE_TASK_REGION: the TCP outside the ball or box around the reference configuration's
 * TCP, or the tool z axis outside the cone around the reference's. */
#define {up}_OUTSIDE_JOINT_BOX {OUTSIDE_JOINT_BOX}
#define {up}_OUTSIDE_TASK_REGION {OUTSIDE_TASK_REGION}

/* Step 3: J-dagger at joint values q (rad, or the robot's length unit for prismatic joints).
 * pinv is row-major: pinv[r * {up}_TASK + c] = J-dagger[r][c], r = joint, c = task row.
 * Returns the status of q. */
int {prefix}_pinv(const double q[{up}_DOF], double pinv[{up}_DOF * {up}_TASK]);

/* Steps 4-5: joint velocities qdot = J-dagger(q) * xdot, then q <- q + qdot * dt.
 * Returns the status of q before the step. */
int {prefix}_step(double q[{up}_DOF], const double xdot[{up}_TASK], double dt);

/* Step 3 for n configurations: q holds n rows of {up}_DOF joint values, pinv receives n
 * J-daggers of {up}_DOF * {up}_TASK values each, exactly what n calls of {prefix}_pinv write.
 * Returns the OR of their statuses (0 when every q is inside; n <= 0: 0, nothing written). */
int {prefix}_pinv_batch(int n, const double *q, double *pinv);

#endif
"""


def interface_source(prefix: str) -> str:
    """C definitions of ``PREFIX_step`` and ``PREFIX_pinv_batch`` on top of ``PREFIX_pinv``
    (the interface of the module docstring; both return its statuses)."""
    up = prefix.upper()
    return f"""
int {prefix}_step(double q[{up}_DOF], const double xdot[{up}_TASK], double dt)
{{
    double pinv[{up}_DOF * {up}_TASK];
    int r, c;
    const int status = {prefix}_pinv(q, pinv);
    for (r = 0; r < {up}_DOF; ++r) {{
        double qdot = 0.0;
        for (c = 0; c < {up}_TASK; ++c)
            qdot += pinv[r * {up}_TASK + c] * xdot[c];
        q[r] += qdot * dt;
    }}
    return status;
}}

int {prefix}_pinv_batch(int n, const double *q, double *pinv)
{{
    int i, status = 0;
    for (i = 0; i < n; ++i, q += {up}_DOF, pinv += {up}_DOF * {up}_TASK)
        status |= {prefix}_pinv(q, pinv);
    return status;
}}
"""


HARNESS_CHUNK = 64
"""Configurations the verification harness passes to one ``PREFIX_pinv_batch`` call."""


def harness_source(prefix: str) -> str:
    """A verification main(): reads ``dt`` then records ``q[DOF] xdot[TASK]`` (raw float64) from
    argv[1], writes ``pinv[DOF*TASK] q_next[DOF] pinv_batch[DOF*TASK] status[3]`` per record to
    argv[2] (float64; the statuses ``PREFIX_pinv`` and ``PREFIX_step`` returned, and what
    ``PREFIX_pinv_batch`` returned for the record's chunk of HARNESS_CHUNK records)."""
    up = prefix.upper()
    return f"""#include <stdio.h>
#include "{prefix}.h"

#define CHUNK {HARNESS_CHUNK}

int main(int argc, char **argv)
{{
    static double q[CHUNK][{up}_DOF], xdot[CHUNK][{up}_TASK], batch[CHUNK][{up}_DOF * {up}_TASK];
    double pinv[{up}_DOF * {up}_TASK], status[3], dt;
    FILE *in, *out;
    int n, k;
    if (argc != 3) return 2;
    in = fopen(argv[1], "rb");
    out = fopen(argv[2], "wb");
    if (in == NULL || out == NULL) return 2;
    if (fread(&dt, sizeof dt, 1, in) != 1) return 3;
    do {{
        for (n = 0; n < CHUNK && fread(q[n], sizeof q[n], 1, in) == 1; ++n)
            if (fread(xdot[n], sizeof xdot[n], 1, in) != 1) return 3;
        status[2] = (double){prefix}_pinv_batch(n, q[0], batch[0]);
        for (k = 0; k < n; ++k) {{
            status[0] = (double){prefix}_pinv(q[k], pinv);
            status[1] = (double){prefix}_step(q[k], xdot[k], dt);
            if (fwrite(pinv, sizeof pinv, 1, out) != 1 || fwrite(q[k], sizeof q[k], 1, out) != 1
                || fwrite(batch[k], sizeof batch[k], 1, out) != 1 || fwrite(status, sizeof status, 1, out) != 1)
                return 4;
        }}
    }} while (n == CHUNK);
    return fclose(out) == 0 ? 0 : 4;
}}
"""


def compiler() -> str:
    """Path of the system C compiler ``cc``; IkpipeError if there is none."""
    cc = shutil.which("cc")
    if cc is None:
        raise IkpipeError("no C compiler 'cc' on PATH; the C export verifies itself by compiling, "
                          "install one (e.g. apt-get install gcc)")
    return cc


def compiler_version() -> str:
    """First line of ``cc --version`` (recorded with each verification)."""
    out = subprocess.run([compiler(), "--version"], capture_output=True, text=True, check=False)
    return out.stdout.splitlines()[0] if out.stdout else "unknown"


def build(sources: dict[str, str], folder: Path, exe: str, flags=CFLAGS) -> Path:
    """Write ``sources`` (name → text) into ``folder`` and compile every .c into ``folder/exe``.

    Compiler diagnostics of generated code are an export bug: VerificationError.
    """
    folder = Path(folder)
    for name, text in sources.items():
        (folder / name).write_text(text, encoding="utf-8")
    c_files = [str(folder / name) for name in sources if name.endswith(".c")]
    cmd = [compiler(), *flags, "-o", str(folder / exe), *c_files, "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0 or proc.stderr.strip():
        raise VerificationError(f"the generated C does not compile cleanly with {' '.join(flags)}:\n"
                                f"{proc.stderr.strip()[:4000]}")
    return folder / exe


def run_harness(export: CExport, q: np.ndarray, xdot: np.ndarray, dt: float, flags=CFLAGS):
    """Compile ``export`` with the harness and run it.

    q ``(N, dof)``, xdot ``(N, task)`` → (pinv ``(N, dof*task)``, q after one step ``(N, dof)``,
    status ``(N,)`` int64 as ``PREFIX_pinv`` returned it). VerificationError if ``PREFIX_step``
    returned another status than ``PREFIX_pinv`` for the same q, or ``PREFIX_pinv_batch`` other
    bits than single calls (J†) or than the OR of their statuses.
    """
    n, dof, task = len(q), export.dof, export.task
    with tempfile.TemporaryDirectory(prefix="ikpipe-cverify-") as tmp:
        sources = {**export.files, "harness.c": harness_source(export.prefix)}
        exe = build(sources, Path(tmp), "harness", flags)
        records = np.concatenate([np.asarray(q, np.float64), np.asarray(xdot, np.float64)], axis=1)
        (Path(tmp) / "in.bin").write_bytes(np.float64(dt).tobytes() + np.ascontiguousarray(records).tobytes())
        proc = subprocess.run([str(exe), str(Path(tmp) / "in.bin"), str(Path(tmp) / "out.bin")],
                              capture_output=True, check=False, timeout=600)
        if proc.returncode != 0:
            raise VerificationError(f"the verification harness exited with code {proc.returncode}")
        out = np.fromfile(Path(tmp) / "out.bin", dtype=np.float64)
    k = dof * task
    width = 2 * k + dof + 3
    if out.size != n * width:
        raise VerificationError(f"the verification harness wrote {out.size} values, expected {n * width}")
    out = out.reshape(n, width)
    pinv, q_next, batch = out[:, :k], out[:, k:k + dof], out[:, k + dof:2 * k + dof]
    status = out[:, -3:].astype(np.int64)
    differ = np.flatnonzero(status[:, 0] != status[:, 1])
    if len(differ):
        i = int(differ[0])
        raise VerificationError(f"{export.prefix}_step returned status {status[i, 1]} but {export.prefix}_pinv "
                                f"{status[i, 0]} at configuration #{i} q = {np.array2string(q[i], precision=17)}")
    differ = np.flatnonzero(np.any(batch.view(np.uint64) != pinv.view(np.uint64), axis=1))
    if len(differ):
        i = int(differ[0])
        raise VerificationError(f"{export.prefix}_pinv_batch wrote another J† than {export.prefix}_pinv at "
                                f"configuration #{i} q = {np.array2string(q[i], precision=17)}")
    chunks = np.arange(0, n, HARNESS_CHUNK)
    expected = np.repeat(np.bitwise_or.reduceat(status[:, 0], chunks) if n else status[:0, 0],
                         np.diff(np.append(chunks, n)))
    differ = np.flatnonzero(status[:, 2] != expected)
    if len(differ):
        i = int(differ[0])
        raise VerificationError(f"{export.prefix}_pinv_batch returned status {status[i, 2]} for the "
                                f"{HARNESS_CHUNK} configurations from #{i - i % HARNESS_CHUNK}, expected the OR "
                                f"of their {export.prefix}_pinv statuses, {expected[i]}")
    return pinv, q_next, status[:, 0]

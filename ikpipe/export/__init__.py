"""Export of a trained model (weight files, C, ONNX) and of the conventional DLS
(C), each verified against Python before it is written (thesis §6.4.3,
Figure 6-24, Appendix E).

Layout of an export folder ``OUT``::

    OUT/text/weights.txt biases.txt layout.json verification.json
    OUT/c/ikpipe.c ikpipe.h verification.json
    OUT/onnx/pinv.onnx verification.json
"""

from __future__ import annotations

from pathlib import Path

from ..errors import IkpipeError
from ..fileio import atomic_output, ensure_writable_dir, write_json_atomic
from .verify import N_VERIFY, VerificationError

def parse_formats(text: str, allowed: tuple[str, ...] | None = None) -> list[str]:
    """``"text,c"`` → ["text", "c"] (deduplicated, in the order given; ``allowed`` None: :data:`FORMATS`);
    IkpipeError otherwise."""
    allowed = FORMATS if allowed is None else allowed
    out = []
    for part in (p.strip() for p in text.split(",")):
        if part not in allowed:
            raise IkpipeError(f"unknown export format {part!r}; choose from {', '.join(allowed)} "
                              "(several separated by commas)")
        if part not in out:
            out.append(part)
    return out


def _finish(folder: Path, fmt: str, paths: list[Path], checks, extra: dict) -> dict:
    """Write verification.json beside the artifacts and return the report."""
    report = {"format": fmt, "files": [p.name for p in paths], "checks": [c.as_dict() for c in checks], **extra}
    write_json_atomic(folder / "verification.json", report)
    return report


def _text(model, robot, folder: Path, n_verify: int, seed: int, prefix: str, onnx_dtype: str) -> tuple:
    from . import text
    files = text.build(model)
    checks = text.verify(files, model, robot, n_verify, seed)
    return text.write(files, ensure_writable_dir(folder)), checks, {}


def _c(model, robot, folder: Path, n_verify: int, seed: int, prefix: str, onnx_dtype: str) -> tuple:
    from . import c
    from .cbuild import CFLAGS, compiler_version
    export = c.generate(model, prefix)
    checks = c.verify(export, model, robot, n_verify, seed)
    paths = export.write(ensure_writable_dir(folder))
    return paths, checks, {"cflags": " ".join(CFLAGS), "compiler": compiler_version()}


def _onnx(model, robot, folder: Path, n_verify: int, seed: int, prefix: str, onnx_dtype: str) -> tuple:
    from . import onnx as onnx_export
    data = onnx_export.build(model, onnx_dtype)
    checks = onnx_export.verify(data, model, robot, n_verify, seed, onnx_dtype)
    with atomic_output(ensure_writable_dir(folder) / onnx_export.FILE) as tmp:
        tmp.write_bytes(data)
    return [folder / onnx_export.FILE], checks, {"opset": onnx_export.OPSET, "dtype": onnx_dtype}


EXPORTERS = {"text": _text, "c": _c, "onnx": _onnx}
"""Format → exporter ``(model, robot, folder, n_verify, seed, prefix, onnx_dtype) -> (paths, checks,
extra)``: it builds the artifacts, verifies them against ``model.predict`` and only then writes
them into ``folder``; ``extra`` goes into the verification report."""

FORMATS = tuple(EXPORTERS)
"""Formats of a learned model, in the order they are produced."""


def export_model(model, robot, formats, out, *, n_verify: int = N_VERIFY, seed: int = 0, prefix: str = "ikpipe",
                 onnx_dtype: str = "float32") -> dict[str, dict]:
    """Export ``model`` (trained for ``robot``: the caller checks) in ``formats`` under ``out/<format>/``.

    Every artifact is built and verified in memory or a temporary folder first and
    written only once it reproduces ``model.predict`` (VerificationError otherwise,
    nothing written for that format; :data:`EXPORTERS`). Returns ``{format: verification report}``.
    """
    unknown = [fmt for fmt in formats if fmt not in EXPORTERS]
    if unknown:
        raise IkpipeError(f"unknown export format {unknown[0]!r}; choose from {', '.join(FORMATS)}")
    if "onnx" in formats:   # refused before the other formats' verification work, not after it
        from . import onnx as onnx_export
        onnx_export.check_supported(model)
    out = ensure_writable_dir(Path(out))
    reports = {}
    for fmt in formats:
        paths, checks, extra = EXPORTERS[fmt](model, robot, out / fmt, n_verify, seed, prefix, onnx_dtype)
        reports[fmt] = _finish(out / fmt, fmt, paths, checks, {"seed": seed, **extra})
    return reports


def export_dls(robot, damping: float, out, *, n_verify: int = N_VERIFY, seed: int = 0,
               prefix: str = "ikpipe") -> dict:
    """Export the exact DLS J† of ``robot`` at damping λ = ``damping`` (robot length unit) as C under
    ``out/c/`` after verifying it against Robot.dls. Returns the verification report."""
    from . import dls_c
    from .cbuild import CFLAGS, compiler_version

    export = dls_c.generate(robot, damping, prefix)
    checks = dls_c.verify(export, robot, damping, n_verify, seed)
    folder = ensure_writable_dir(Path(out) / "c")
    paths = export.write(folder)
    return _finish(folder, "c", paths, checks, {"seed": seed, "damping": damping, "cflags": " ".join(CFLAGS),
                                                "compiler": compiler_version()})


__all__ = ["FORMATS", "VerificationError", "export_dls", "export_model", "parse_formats"]

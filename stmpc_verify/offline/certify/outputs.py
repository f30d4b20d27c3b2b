"""Writing a certificate and its report (atomically)."""

from __future__ import annotations

from pathlib import Path

from stmpc_verify.core.certificate import Certificate


# -- files ------------------------------------------------------------------------------------
def write_outputs(cert: Certificate, json_dir: Path, report_dir: Path) -> tuple[Path, Path]:
    """Write ``json_dir/<name>.json`` and ``report_dir/<name>/index.{md,html}`` atomically.

    Parameters
    ----------
    cert : Certificate
    json_dir, report_dir : Path
        Folders of the certificate and of the report folder ``<name>/``.

    Returns
    -------
    (Path, Path)
        The certificate file and the report folder.
    """
    from stmpc_verify.core.io import atomic_write_text
    from stmpc_verify.offline.report import render_report

    path = atomic_write_text(Path(json_dir) / f"{cert.name}.json", cert.to_json())
    out = render_report(cert, Path(report_dir) / cert.name)
    return path, out

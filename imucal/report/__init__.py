"""The pipeline's HTML report (one self-contained file, figures embedded as PNG data).

:func:`build_report` returns the page, :func:`write_report` writes it atomically.
"""

from imucal.report.build import build_report, write_report

__all__ = ["build_report", "write_report"]

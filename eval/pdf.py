"""The PDF printer: an HTML page printed to PDF by headless Chromium (``mmv report --pdf``).

Any page works; the report's print stylesheet lays it out on A4.
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from pathlib import Path

from mmv.errors import InputError
from mmv.files import write_bytes_atomic

CHROMIUM_NAMES = ("chromium", "chromium-browser")


def find_chromium() -> str | None:
    """The path of a Chromium executable on PATH, or None."""
    for name in CHROMIUM_NAMES:
        path = shutil.which(name)
        if path:
            return path
    return None


def chromium_args(user_data_dir: str) -> list[str]:
    """Flags for a headless Chromium that talks to no network service of its own."""
    return ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
            "--disable-background-networking", "--disable-component-update", "--disable-sync",
            f"--user-data-dir={user_data_dir}"]


def print_pdf(html_path: Path, pdf_path: Path, timeout_s: float = 120.0) -> None:
    """Print an HTML file to PDF with headless Chromium (its print CSS applies).

    Raises
    ------
    InputError
        Chromium is not installed (the message says how to install it), or it failed.
    """
    exe = find_chromium()
    if exe is None:
        raise InputError(f"--pdf {pdf_path}: Chromium was not found on PATH; install it "
                         "(Debian/Ubuntu: apt-get install chromium) or leave out --pdf; the "
                         "HTML report can also be printed from any browser")
    pdf_path = Path(pdf_path)
    with tempfile.TemporaryDirectory() as profile:
        # Printed into the private folder, then written through mmv's one writer, which
        # never replaces anything but a regular file and leaves nothing on a full disk.
        tmp_pdf = Path(profile) / "page.pdf"
        cmd = [exe, *chromium_args(profile), "--no-pdf-header-footer",
               f"--print-to-pdf={tmp_pdf}", Path(html_path).resolve().as_uri()]
        try:
            r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
        except subprocess.TimeoutExpired:
            raise InputError(f"--pdf {pdf_path}: Chromium did not finish in {timeout_s:g} s")\
                from None
        if r.returncode != 0 or not tmp_pdf.is_file():
            last = (r.stderr.strip().splitlines() or ["no output"])[-1]
            raise InputError(f"--pdf {pdf_path}: Chromium failed (status {r.returncode}): "
                             f"{last}")
        write_bytes_atomic(pdf_path, tmp_pdf.read_bytes())

"""The PDF printer: an HTML page printed to PDF by headless Chromium (``mmv report --pdf``).

Any page works; the report's print stylesheet lays it out on A4.
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from pathlib import Path

from mmv.errors import InputError, OutputError
from mmv.formats.files import write_bytes_atomic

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


def require_chromium(pdf_path: Path | str) -> str:
    """The Chromium :func:`print_pdf` will run, checked before a command does its work.

    Raises
    ------
    InputError
        Chromium is not installed; the message says how to install it.
    """
    exe = find_chromium()
    if exe is None:
        raise InputError(f"--pdf {pdf_path}: Chromium was not found on PATH; install it "
                         "(Debian/Ubuntu: apt-get install chromium) or leave out --pdf; the "
                         "HTML report can also be printed from any browser")
    return exe


def print_pdf(html_path: Path, pdf_path: Path, timeout_s: float = 120.0) -> None:
    """Print an HTML file to PDF with headless Chromium (its print CSS applies).

    Raises
    ------
    InputError
        Chromium is not installed (the message says how to install it), or it failed.
    OutputError
        The PDF could not be written; nothing is left at ``pdf_path``.
    """
    data = _print(Path(html_path).resolve(), pdf_path, timeout_s)
    # Written through mmv's one writer, which never replaces anything but a regular file
    # and leaves nothing on a full disk.
    write_bytes_atomic(Path(pdf_path), data)


def pdf_of_page(page: str, pdf_path: Path | str, timeout_s: float = 120.0) -> bytes:
    """The PDF of an HTML page (a self-contained one: it is printed from a private folder),
    for a command that writes the page and its PDF together or not at all.

    ``pdf_path`` names the PDF in the messages. Errors as :func:`print_pdf`; nothing is
    written outside a private temporary folder.
    """
    with _private_folder(pdf_path) as folder:
        html = Path(folder) / "page.html"
        try:
            html.write_text(page, encoding="utf-8")
        except OSError as e:
            raise OutputError(f"--pdf {pdf_path}: cannot write the page to print in "
                              f"{folder}: {e.strerror or e}") from None
        return _print(html, pdf_path, timeout_s)


def _print(html: Path, pdf_path: Path | str, timeout_s: float) -> bytes:
    """The bytes of the PDF Chromium prints of the HTML file ``html`` (absolute)."""
    exe = require_chromium(pdf_path)
    with _private_folder(pdf_path) as profile:
        # Printed into the private folder: Chromium writes its file in place, and a PDF it
        # leaves half-written must never be the user's.
        tmp_pdf = Path(profile) / "page.pdf"
        cmd = [exe, *chromium_args(profile), "--no-pdf-header-footer",
               f"--print-to-pdf={tmp_pdf}", html.as_uri()]
        try:
            r = subprocess.run(cmd, capture_output=True, text=True, errors="replace",
                               timeout=timeout_s)
        except subprocess.TimeoutExpired:
            raise InputError(f"--pdf {pdf_path}: Chromium did not finish in {timeout_s:g} s")\
                from None
        except OSError as e:  # an executable that cannot be run
            raise InputError(f"--pdf {pdf_path}: Chromium ({exe}) could not be started: "
                             f"{e.strerror or e}") from None
        if r.returncode != 0 or not tmp_pdf.is_file():
            last = (r.stderr.strip().splitlines() or ["no output"])[-1]
            raise InputError(f"--pdf {pdf_path}: Chromium failed (status {r.returncode}): "
                             f"{last}")
        try:
            return tmp_pdf.read_bytes()
        except OSError as e:
            raise InputError(f"--pdf {pdf_path}: Chromium's PDF cannot be read: "
                             f"{e.strerror or e}") from None


def _private_folder(pdf_path: Path | str) -> tempfile.TemporaryDirectory:
    try:
        return tempfile.TemporaryDirectory(prefix="mmv-pdf-")
    except OSError as e:
        raise OutputError(f"--pdf {pdf_path}: cannot make a temporary folder: "
                          f"{e.strerror or e}") from None

"""The PDF printer against stand-in Chromium executables (the real one: test_report_browser)."""

import os
from pathlib import Path

import pytest

from mmv.errors import InputError
from mmv.eval.pdf import chromium_args, find_chromium, print_pdf


def _fake_chromium(folder: Path, script: str) -> None:
    exe = folder / "chromium"
    exe.write_text("#!/bin/sh\n" + script)
    exe.chmod(0o755)


@pytest.fixture
def page(tmp_path) -> Path:
    html = tmp_path / "page.html"
    html.write_text("<!DOCTYPE html><p>hello</p>", encoding="utf-8")
    return html


def test_no_chromium_says_how_to_install_it(page, tmp_path, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    assert find_chromium() is None
    with pytest.raises(InputError, match=r"--pdf .*out\.pdf: Chromium was not found on PATH; "
                                         r"install it \(Debian/Ubuntu: apt-get install chromium"):
        print_pdf(page, tmp_path / "out.pdf")


def test_the_pdf_lands_whole_at_its_path(page, tmp_path, monkeypatch):
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    # Writes the file --print-to-pdf names, as Chromium does; the printer then renames it.
    _fake_chromium(bin_dir, 'for a in "$@"; do case "$a" in --print-to-pdf=*) '
                            'printf "%%PDF-1.4 fake" > "${a#--print-to-pdf=}";; esac; done\n')
    monkeypatch.setenv("PATH", str(bin_dir))
    assert find_chromium() == str(bin_dir / "chromium")
    out = tmp_path / "deep" / "report.pdf"
    print_pdf(page, out)
    assert out.read_bytes() == b"%PDF-1.4 fake"
    assert os.listdir(out.parent) == ["report.pdf"]


def test_a_failing_chromium_is_one_line_with_its_last_words(page, tmp_path, monkeypatch):
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    _fake_chromium(bin_dir, 'echo "starting" >&2\necho "cannot open display" >&2\nexit 3\n')
    monkeypatch.setenv("PATH", str(bin_dir))
    out = tmp_path / "report.pdf"
    with pytest.raises(InputError, match=r"Chromium failed \(status 3\): cannot open display$"):
        print_pdf(page, out)
    assert not out.exists() and sorted(os.listdir(tmp_path)) == ["bin", "page.html"]


def test_a_chromium_that_hangs_is_stopped(page, tmp_path, monkeypatch):
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    _fake_chromium(bin_dir, "exec sleep 30\n")
    monkeypatch.setenv("PATH", f"{bin_dir}:/usr/bin:/bin")
    with pytest.raises(InputError, match=r"Chromium did not finish in 0\.5 s"):
        print_pdf(page, tmp_path / "report.pdf", timeout_s=0.5)


def test_chromium_talks_to_no_service_of_its_own():
    args = chromium_args("/tmp/profile")
    assert "--headless" in args and "--disable-background-networking" in args
    assert "--user-data-dir=/tmp/profile" in args


# mmv report --pdf: the page and its PDF are written together, or neither is.

_PRINTS = ('for a in "$@"; do case "$a" in --print-to-pdf=*) '
           'printf "%%PDF-1.4 fake" > "${a#--print-to-pdf=}";; esac; done\n')


def _report(session: Path, folder: Path):
    from click.testing import CliRunner

    from mmv.cli import main

    return CliRunner().invoke(main, ["report", str(session), "--methods", "park",
                                     "-o", str(folder / "r.html"),
                                     "--pdf", str(folder / "r.pdf")])


def _earlier_page(tmp_path: Path) -> Path:
    out = tmp_path / "out"
    out.mkdir()
    (out / "r.html").write_text("an earlier report")
    return out


def _refused(r, message: str) -> None:
    assert r.exit_code == 2, r.output
    assert r.stderr.startswith("mmv: error: ") and r.stderr.count("\n") == 1, r.stderr
    assert message in r.stderr and "wrote" not in r.stdout


def test_report_without_chromium_refuses_before_the_work(poses_session, tmp_path,
                                                         monkeypatch):
    import mmv.eval.report as report

    def no_work(*args, **kwargs):
        raise AssertionError("the report was computed before Chromium was looked for")

    monkeypatch.setattr(report, "collect_report", no_work)
    monkeypatch.setenv("PATH", str(tmp_path / "nothing"))
    out = _earlier_page(tmp_path)
    _refused(_report(poses_session, out), "Chromium was not found on PATH")
    assert os.listdir(out) == ["r.html"] and (out / "r.html").read_text() == "an earlier report"


def test_report_with_a_failing_chromium_keeps_the_earlier_page(poses_session, tmp_path,
                                                               monkeypatch):
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    _fake_chromium(bin_dir, 'echo "cannot open display" >&2\nexit 3\n')
    monkeypatch.setenv("PATH", str(bin_dir))
    out = _earlier_page(tmp_path)
    _refused(_report(poses_session, out), "Chromium failed (status 3): cannot open display")
    assert os.listdir(out) == ["r.html"] and (out / "r.html").read_text() == "an earlier report"


def test_report_writes_the_page_and_its_pdf(poses_session, tmp_path, monkeypatch):
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    _fake_chromium(bin_dir, _PRINTS)
    monkeypatch.setenv("PATH", str(bin_dir))
    out = _earlier_page(tmp_path)
    r = _report(poses_session, out)
    assert r.exit_code == 0, r.output
    assert f"wrote {out / 'r.html'}" in r.stdout and f"wrote {out / 'r.pdf'}" in r.stdout
    assert sorted(os.listdir(out)) == ["r.html", "r.pdf"]
    assert (out / "r.html").read_text().startswith("<!DOCTYPE html>")
    assert (out / "r.pdf").read_bytes() == b"%PDF-1.4 fake"


@pytest.mark.parametrize("fault", ["disk full at the pdf", "pdf rename refused"])
def test_report_writes_neither_when_the_pdf_cannot_be_written(poses_session, tmp_path,
                                                              monkeypatch, fault):
    import errno

    import mmv.formats.files as files

    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    _fake_chromium(bin_dir, _PRINTS)
    monkeypatch.setenv("PATH", str(bin_dir))
    out = _earlier_page(tmp_path)
    if fault == "disk full at the pdf":
        real_write = files._write_fully

        def write(fd, data):
            if data.startswith(b"%PDF"):
                os.write(fd, data[:4])
                raise OSError(errno.ENOSPC, "No space left on device")
            real_write(fd, data)

        monkeypatch.setattr(files, "_write_fully", write)
        message = "No space left on device"
    else:
        # The page is renamed into place, then the PDF's rename is refused: the page must
        # be put back as it was.
        real_replace = os.replace

        def replace(src, dst):
            if str(dst).endswith("r.pdf"):
                raise PermissionError(errno.EACCES, "Permission denied")
            real_replace(src, dst)

        monkeypatch.setattr(files.os, "replace", replace)
        message = "Permission denied"
    r = _report(poses_session, out)
    monkeypatch.undo()
    _refused(r, message)
    assert os.listdir(out) == ["r.html"] and (out / "r.html").read_text() == "an earlier report"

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

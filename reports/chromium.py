"""Headless Chromium: the report's PDF, and a screenshot with the console log (for the tests).

Chromium runs offline and alone: no sandbox (CI runs as root), no GPU, no
background networking, component updates or sync, a throw-away profile
directory. ``DRACON_CHROMIUM`` names the program when it is not on PATH as
``chromium``, ``chromium-browser`` or ``google-chrome``.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from pathlib import Path

from dracon.errors import DraconError

__all__ = ["find_chromium", "print_pdf", "screenshot", "ChromiumError", "FLAGS"]

FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-extensions",
         "--hide-scrollbars")
_TIMEOUT = 120


class ChromiumError(DraconError):
    """Chromium failed to print or render the report."""


def find_chromium():
    """The Chromium program, or None.

    Returns
    -------
    str or None
    """
    env = os.environ.get("DRACON_CHROMIUM")
    if env:
        return shutil.which(env)
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


def _run(chromium, args, what):
    with tempfile.TemporaryDirectory(prefix="dracon-chromium-") as profile:
        argv = [chromium, *FLAGS, f"--user-data-dir={profile}", *args]
        try:
            p = subprocess.run(argv, capture_output=True, text=True, timeout=_TIMEOUT, check=False)
        except subprocess.TimeoutExpired:
            raise ChromiumError(f"chromium did not finish {what} in {_TIMEOUT} s") from None
        except OSError as exc:
            raise ChromiumError(f"cannot run {chromium}: {exc.strerror or exc}") from None
    if p.returncode != 0:
        tail = " ".join(p.stderr.split()[-40:])
        raise ChromiumError(f"chromium failed {what} (exit {p.returncode}): {tail}")
    return p


def print_pdf(chromium, html_path, pdf_path):
    """Print ``html_path`` to ``pdf_path`` (A4, no header/footer).

    Raises
    ------
    ChromiumError
        When Chromium fails or writes no PDF.
    """
    _run(chromium, ["--no-pdf-header-footer", f"--print-to-pdf={Path(pdf_path).absolute()}",
                    Path(html_path).absolute().as_uri()], "printing the PDF")
    if not Path(pdf_path).is_file() or Path(pdf_path).stat().st_size == 0:
        raise ChromiumError(f"chromium wrote no PDF at {pdf_path}")


def screenshot(chromium, html_path, png_path, size=(1200, 2400)):
    """Render ``html_path`` into a PNG and return Chromium's console log lines.

    Returns
    -------
    list of str
        The ``CONSOLE`` lines Chromium logged (JavaScript errors and
        console messages of the page).
    """
    p = _run(chromium, ["--enable-logging=stderr", "--v=0", f"--window-size={size[0]},{size[1]}",
                        f"--screenshot={Path(png_path).absolute()}", Path(html_path).absolute().as_uri()],
             "rendering a screenshot")
    return [line for line in p.stderr.splitlines() if "CONSOLE" in line]

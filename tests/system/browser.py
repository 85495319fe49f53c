"""A real headless Chromium for the operator page's tests (Debian's chromium and
chromium-driver, driven by selenium), or the calling test skipped with the reason; with
MOWER_REQUIRE_BROWSER=1 (CI sets it) it fails instead. Nothing is downloaded: selenium is
given the driver's path, so its manager never looks for a browser of its own."""

from __future__ import annotations

import importlib.util
import os
import shutil

import pytest

CHROMIUM = ("chromium", "chromium-browser")
DRIVER = "chromedriver"


def _missing(reason: str):
    if os.environ.get("MOWER_REQUIRE_BROWSER") == "1":
        pytest.fail(f"MOWER_REQUIRE_BROWSER=1 but {reason}", pytrace=False)
    pytest.skip(reason)


def chromium(width: int, height: int, extra: tuple[str, ...] = ()):
    """A headless Chromium of that window size (a selenium WebDriver); ``extra``: more
    command line switches."""
    if importlib.util.find_spec("selenium") is None:
        _missing("selenium is not installed (pip install -e '.[test]')")
    browser = next((p for p in map(shutil.which, CHROMIUM) if p), None)
    driver = shutil.which(DRIVER)
    if browser is None or driver is None:
        _missing("chromium or chromedriver is not installed (apt-get install chromium "
                 "chromium-driver)")  # fmt: skip
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = browser
    for arg in (
        "--headless=new",
        "--no-sandbox",  # as root (CI): Chromium's sandbox needs an unprivileged user
        "--disable-dev-shm-usage",
        "--disable-gpu",
        "--no-first-run",
        "--disable-extensions",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--hide-scrollbars",
        "--force-device-scale-factor=1",
        f"--window-size={width},{height}",
        *extra,
    ):
        opts.add_argument(arg)
    return webdriver.Chrome(service=Service(driver), options=opts)

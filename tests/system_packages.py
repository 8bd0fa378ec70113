"""Tests that need a system package skip, naming the package, where it is not installed;
where CI installed them (``.ci/run`` sets TRACKPILOT_SYSTEM_PACKAGES=required) they run,
and fail if the package is missing after all."""

import os
import shutil

import pytest

from mission.files.replay import vulkan_drivers

__all__ = ["CHROMIUM", "needs_chromium", "needs_vulkan"]

REQUIRED = os.environ.get("TRACKPILOT_SYSTEM_PACKAGES") == "required"
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def _needs(present: bool, package: str, what: str) -> pytest.MarkDecorator:
    return pytest.mark.skipif(
        not present and not REQUIRED,
        reason=f"{what} needs {package}, which is not installed: apt-get install {package}",
    )


needs_vulkan = _needs(bool(vulkan_drivers()), "mesa-vulkan-drivers", "headless rendering")
needs_chromium = _needs(CHROMIUM is not None, "chromium", "the page in a headless browser")

"""A verification rung whose tools are missing: a skip on a developer's machine, a failure under
CI=true, where every rung must run (`make setup` / `make gvsoc` install what they need)."""
import os
import shutil

import pytest


def rung_unavailable(why: str):
    if os.environ.get("CI") == "true":
        pytest.fail(f"{why} (CI=true: this rung must run)")
    pytest.skip(why)


@pytest.fixture
def host_tools():
    """gcc and make, which the host rung builds with (`pytest.mark.usefixtures("host_tools")`)."""
    missing = [tool for tool in ("gcc", "make") if shutil.which(tool) is None]
    if missing:
        rung_unavailable(f"needs {' and '.join(missing)}")

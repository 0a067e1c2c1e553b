"""The estimator's χ² misfit limit without scipy.stats (its import cost seconds at start-up)."""

import pytest
from scipy.stats import chi2

from nfs_ros.core.estimators import MISFIT_P, _misfit_limit


@pytest.mark.parametrize("dof", [1, 2, 3, 5, 8, 13, 40, 200])
def test_misfit_limit_is_scipys_chi2_isf(dof: int) -> None:
    assert _misfit_limit(dof) == pytest.approx(chi2.isf(MISFIT_P, dof), rel=1e-9)


def test_estimators_do_not_import_scipy() -> None:
    import subprocess
    import sys

    code = "import sys, nfs_ros.core.estimators; print('scipy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"

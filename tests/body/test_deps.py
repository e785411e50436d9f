"""body/deps.py: Anny and roma without their costly side imports, with the same arithmetic."""
from __future__ import annotations

import os
import subprocess
import sys

import torch

from phorhum_cli.body.deps import import_roma, rigid_homogeneous


def _fresh_python(code: str, timeout: int = 300, **kw) -> list[str]:
    """Run ``code`` in a new interpreter (so nothing is imported yet); its stdout's words."""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout, **kw)
    assert out.returncode == 0, out.stderr
    return out.stdout.split()


def test_rigid_homogeneous_is_romas_bit_for_bit():
    """Values and gradients equal roma.Rigid(...).to_homogeneous() exactly."""
    roma = import_roma()
    torch.manual_seed(0)
    R = roma.random_rotmat((2, 7)).requires_grad_()
    t = torch.randn(2, 7, 3, requires_grad=True)
    ours, ref = rigid_homogeneous(R, t), roma.Rigid(R, t).to_homogeneous()
    assert ours.shape == (2, 7, 4, 4) and torch.equal(ours, ref)
    w = torch.randn_like(ref)
    g_ours = torch.autograd.grad((ours * w).sum(), [R, t])
    g_ref = torch.autograd.grad((ref * w).sum(), [R, t])
    assert all(torch.equal(a, b) for a, b in zip(g_ours, g_ref))


def test_fit_imports_no_dynamo():
    """Anny, roma and the fit's optimiser leave torch._dynamo unimported (1.7 s of start-up)."""
    code = ("import sys, torch\n"
            "from phorhum_cli.body.deps import import_anny, import_roma\n"
            "import_anny(); roma = import_roma()\n"
            "from phorhum_cli.body.adam import Adam\n"
            "x = torch.zeros(3, requires_grad=True); o = Adam([x], lr=0.1)\n"
            "(x - 1).pow(2).sum().backward(); o.step()\n"
            "R = roma.rotvec_to_rotmat(torch.tensor([0.0, 0.0, 1.0]))\n"
            "assert abs(float(R[0, 1]) + 0.8414709848) < 1e-6, R\n"
            "print('torch._dynamo' in sys.modules)\n"
            "import torch._dynamo; print(torch._dynamo.disable is not None)\n")
    assert _fresh_python(code) == ["False", "True"]


def test_posing_a_body_imports_no_sympy():
    """A body posed and differentiated (what a fit does) leaves torch's symbolic shapes and sympy
    unimported (0.7 s of start-up), and Anny's kinematics still agree with roma's transforms."""
    code = ("import sys, torch\n"
            "from phorhum_cli.body.model import get_body\n"
            "body = get_body('cpu')\n"
            "ph = torch.full((1, 6), 0.5, requires_grad=True)\n"
            "pose = body.pose_matrices({'upperarm01.L': [0.0, 0.3, 0.2]})\n"
            "for subset in (None, torch.arange(0, 13000, 97)):\n"
            "    rest = body.rest(ph, subset)\n"
            "    out = body.pose_rest(rest, pose, torch.eye(3)[None], torch.zeros(1, 3), keypoints=subset is None)\n"
            "    out.vertices.sum().backward()\n"
            "print('sympy' in sys.modules, 'torch.fx.experimental.symbolic_shapes' in sys.modules)\n"
            "import anny.utils.kinematics as k, roma\n"
            "R = roma.random_rotmat((3, 5)); t = torch.randn(3, 5, 3)\n"
            "print(bool(torch.equal(k._rigid(R, t), roma.Rigid(R, t).to_homogeneous())))\n")
    assert _fresh_python(code, timeout=600) == ["False", "False", "True"]


def test_mediapipe_defers_pyplot():
    """Importing MediaPipe the way detection does leaves pyplot unexecuted until it is used."""
    code = ("import sys\n"
            "from phorhum_cli.detect.people import _mp\n"
            "mp = _mp(); assert mp.solutions.pose.Pose is not None\n"
            "print('matplotlib.font_manager' in sys.modules, 'matplotlib.rcsetup' in sys.modules)\n"
            "import matplotlib.pyplot as plt\n"
            "fig = plt.figure(); print(type(fig).__name__, 'matplotlib.font_manager' in sys.modules)\n"
            "import matplotlib, matplotlib.colors as mc\n"
            "print(matplotlib.__version__ == matplotlib.__version__.strip(), mc.to_hex('red'))\n")
    assert _fresh_python(code, env={**os.environ, "MPLBACKEND": "Agg"}) == ["False", "False", "Figure", "True", "True", "#ff0000"]


def test_deferred_matplotlib_loads_on_a_submodule_import_first():
    """Where the first use of matplotlib after detection is a submodule import, the real package
    loads under it (its __path__ read through the stand-in) and the submodule works."""
    code = ("import sys\n"
            "from phorhum_cli.detect.people import _mp\n"
            "mp = _mp()\n"
            "from matplotlib import colors\n"
            "import matplotlib.cm as cm\n"
            "print(colors.to_hex('blue'), type(sys.modules['matplotlib']).__name__, cm.viridis.name)\n")
    assert _fresh_python(code, env={**os.environ, "MPLBACKEND": "Agg"}) == ["#0000ff", "module", "viridis"]

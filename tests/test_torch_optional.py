"""torch is optional: the package, its envs and every backend but "torch" work with torch blocked from
import, and asking for the torch backend then says which extra to install."""

from __future__ import annotations

import subprocess
import sys
import textwrap


def test_cavity_env_and_its_envs_never_import_torch() -> None:
    code = textwrap.dedent(
        """
        import sys
        sys.modules["torch"] = None  # any `import torch` now raises ImportError
        import cavity_env, cavity_env.envs, cavity_env.physics, cavity_env.scene, cavity_env.mesh
        import cavity_env.experiments, cavity_env.cli
        import gymnasium as gym
        from cavity_env.envs.reach import CavityReachEnv
        env = CavityReachEnv("sphere", overrides={"simulation.backend": "numpy"})
        env.reset(seed=0)
        env.step(env.action_space.sample())
        env = gym.make("CavityReach-v0")
        env.reset(seed=0)
        assert sys.modules["torch"] is None
        loaded = sorted(m for m in sys.modules if m.startswith("cavity_env.physics.torch_backend"))
        assert not loaded, loaded
        try:
            CavityReachEnv("sphere", overrides={"simulation.backend": "torch"}).reset(seed=0)
        except ImportError as err:
            print("refused:", err)
        else:
            raise AssertionError("the torch backend ran without torch")
        """
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    assert "cavity-env[torch]" in out.stdout, out.stdout

"""RL Zoo integration: registration of ``memory_ppo`` and real zoo runs of ``python -m sb3_memory.zoo``.

The zoo runs are subprocesses: importing rl_zoo3 patches gymnasium's ``TimeLimit`` for the whole
process, which must not leak into the other tests.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest

from sb3_memory import MemoryPPO, MlpGruPolicy, MlpGTrXLPolicy
from sb3_memory.zoo import main, register_with_zoo

CONF_FILE = Path(__file__).resolve().parents[1] / "examples" / "zoo" / "memory_ppo.py"
ENV_ID = "sb3_memory/CueRecall-v0"
HAS_ZOO = importlib.util.find_spec("rl_zoo3") is not None
needs_zoo = pytest.mark.skipif(not HAS_ZOO, reason="rl_zoo3 is not installed (pip install rl_zoo3)")

# Policy -> extra zoo arguments; the GRU is the conf file's own choice, the GTrXL an override.
POLICIES = {
    "MlpGruPolicy": [],
    "MlpGTrXLPolicy": [
        "-params",
        "policy:'MlpGTrXLPolicy'",
        "policy_kwargs:dict(memory_kwargs=dict(d_model=16, n_layers=1, n_heads=2, mem_len=8))",
    ],
}


def run_zoo(*arguments: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    command = [sys.executable, "-m", "sb3_memory.zoo", *arguments]
    result = subprocess.run(command, cwd=cwd, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, f"{' '.join(command)} failed:\n{result.stdout[-3000:]}\n{result.stderr[-3000:]}"
    return result


@pytest.fixture(scope="module", params=list(POLICIES))
def zoo_run(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> tuple[str, Path]:
    """Train through the zoo for one rollout (8 envs x 64 steps); returns the policy and the log folder."""
    if not HAS_ZOO:
        pytest.skip("rl_zoo3 is not installed (pip install rl_zoo3)")
    policy: str = request.param
    logs = tmp_path_factory.mktemp(f"zoo_{policy}")
    run_zoo(
        "train",
        *("--algo", "memory_ppo", "--env", ENV_ID, "--conf-file", str(CONF_FILE)),
        *("-n", "512", "--seed", "0", "--num-threads", "1", "--eval-freq", "-1", "--verbose", "0", "-f", str(logs)),
        *POLICIES[policy],
        cwd=logs,
    )
    return policy, logs


@needs_zoo
def test_zoo_train_saves_a_model_that_memory_ppo_loads(zoo_run: tuple[str, Path]) -> None:
    policy, logs = zoo_run
    run_folder = logs / "memory_ppo" / f"{ENV_ID.replace('/', '-')}_1"
    model = MemoryPPO.load(run_folder / f"{ENV_ID.replace('/', '-')}.zip", device="cpu")
    assert type(model.policy) is {"MlpGruPolicy": MlpGruPolicy, "MlpGTrXLPolicy": MlpGTrXLPolicy}[policy]
    assert model.num_timesteps == 512
    assert model.n_steps == 64 and model.batch_size == 256  # from the conf file
    action, state = model.predict(np.zeros(3, dtype=np.float32), episode_start=np.array([True]), deterministic=True)
    assert action.shape == () and state is not None
    assert (run_folder / ENV_ID.replace("/", "-") / "config.yml").read_text().count(policy) == 1


@needs_zoo
@pytest.mark.parametrize("zoo_run", ["MlpGruPolicy"], indirect=True)
def test_zoo_enjoy_runs_the_trained_model(zoo_run: tuple[str, Path]) -> None:
    if importlib.util.find_spec("requests") is None:
        pytest.skip("rl_zoo3's enjoy imports requests, which rl_zoo3 2.9.2 does not declare (pip install requests)")
    _, logs = zoo_run
    result = run_zoo(
        "enjoy",
        *("--algo", "memory_ppo", "--env", ENV_ID, "-f", str(logs), "-n", "45", "--no-render", "--num-threads", "1"),
        cwd=logs,
    )
    assert "Mean reward" in result.stdout


def test_train_without_conf_file_is_refused_before_the_zoo_runs(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as error:
        main(["train", "--algo", "memory_ppo", "--env", ENV_ID])
    assert error.value.code == 2
    assert "--conf-file" in capsys.readouterr().err


def test_register_without_rl_zoo3_names_the_install_command(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "rl_zoo3", None)  # makes `import rl_zoo3` raise ImportError
    with pytest.raises(ImportError, match="pip install rl_zoo3"):
        register_with_zoo()


def fake_zoo(monkeypatch: pytest.MonkeyPatch) -> types.SimpleNamespace:
    """Stand-ins for the rl_zoo3 modules that register_with_zoo touches (without importing the real zoo)."""
    names = ("rl_zoo3", "rl_zoo3.utils", "rl_zoo3.train", "rl_zoo3.hyperparams_opt")
    package, utils, train, hyperparams_opt = (types.ModuleType(name) for name in names)
    utils.ALGOS = {"ppo_lstm": object}  # type: ignore[attr-defined]
    train.ALGOS = dict(utils.ALGOS)  # type: ignore[attr-defined]  # a copy, as a future zoo might hold
    hyperparams_opt.HYPERPARAMS_SAMPLER = {"ppo_lstm": "lstm sampler"}  # type: ignore[attr-defined]
    hyperparams_opt.HYPERPARAMS_CONVERTER = {"ppo_lstm": "lstm converter"}  # type: ignore[attr-defined]
    package.utils, package.train, package.hyperparams_opt = utils, train, hyperparams_opt  # type: ignore[attr-defined]
    for module in (package, utils, train, hyperparams_opt):
        monkeypatch.setitem(sys.modules, module.__name__, module)
    return types.SimpleNamespace(utils=utils, train=train, hyperparams_opt=hyperparams_opt)


def test_register_is_idempotent_and_reaches_every_copy_of_algos(monkeypatch: pytest.MonkeyPatch) -> None:
    zoo = fake_zoo(monkeypatch)
    register_with_zoo()
    register_with_zoo()
    assert zoo.utils.ALGOS == zoo.train.ALGOS == {"ppo_lstm": object, "memory_ppo": MemoryPPO}
    assert zoo.hyperparams_opt.HYPERPARAMS_SAMPLER["memory_ppo"] == "lstm sampler"
    assert zoo.hyperparams_opt.HYPERPARAMS_CONVERTER["memory_ppo"] == "lstm converter"


def test_register_refuses_to_replace_another_memory_ppo(monkeypatch: pytest.MonkeyPatch) -> None:
    zoo = fake_zoo(monkeypatch)
    zoo.train.ALGOS["memory_ppo"] = object
    with pytest.raises(ValueError, match="already has an algorithm 'memory_ppo'"):
        register_with_zoo()
    assert "memory_ppo" not in zoo.utils.ALGOS  # nothing registered halfway

"""Study configuration files (study/config.py, study/default_study.toml)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from study.config import (
    ConfigError,
    StudyConfig,
    default_config,
    load_config,
    parse_config,
)
from study.dmp import ParameterLayout
from study.raters import ExactSensor, RelativeRater, SignedRater, StarRater


def test_default_file_is_the_papers_simulated_setup() -> None:
    config = default_config()
    assert config == StudyConfig()  # the shipped file spells out the model's defaults
    np.testing.assert_allclose(config.targets.distances, np.linspace(2.4, 4.0, 10), atol=5e-4)
    assert config.targets.diameter == 0.10 and config.targets.radius == 0.05
    assert config.max_iterations == 120
    assert (config.dmp.n_kernels, config.dmp.alpha_z, config.dmp.alpha_x) == (25, 48.0, 2.0)
    assert config.power.n_best == 5 and config.power.tie_break == "newest"
    assert config.conditions == ("unsigned", "signed")
    assert config.external_id_params == ("PROLIFIC_PID",)
    assert config.throw.release_time is None  # the demonstration's
    assert config.throw.dt == 1 / 240
    assert config.view.landing_inset is False  # a study opts in to the top-down inset
    assert parse_config("[view]\nlanding_inset = true\n").view.landing_inset is True
    assert config.view.camera == "follow"  # the close landing shot unless a study asks otherwise
    assert parse_config('[view]\ncamera = "fixed"\n').view.camera == "fixed"


def test_real_preset_is_the_basket_and_its_ball() -> None:
    config = parse_config('[targets]\npreset = "real"\n')
    assert (config.targets.diameter, config.targets.ball_diameter) == (0.20, 0.13)
    override = parse_config('[targets]\npreset = "real"\ndiameter = 0.3\n')
    assert (override.targets.diameter, override.targets.ball_diameter) == (0.3, 0.13)


def test_a_partial_file_fills_in_the_defaults(tmp_path: Path) -> None:
    path = tmp_path / "study.toml"
    path.write_text('name = "Pilot"\nslug = "pilot-1"\nconditions = ["signed"]\n'
                    '[power]\nsigma_g = [0.01, 0.02, 0.0, 0.02, 0.0, 0.02, 0.0]\nseed = 7\n')
    config = load_config(path)
    assert (config.name, config.slug, config.conditions) == ("Pilot", "pilot-1", ("signed",))
    assert config.power.sigma_g == (0.01, 0.02, 0.0, 0.02, 0.0, 0.02, 0.0)
    assert config.targets == StudyConfig().targets


def test_to_toml_reads_back_equal() -> None:
    config = parse_config('conditions = ["exact"]\ncompletion_code = "C0DE \\"42\\""\n'
                          '[throw]\nrelease_time = 0.9\nmode = "kinematic"\n'
                          '[power]\nsigma_w = [1.0, 2.5]\nseed = 3\n')
    assert parse_config(config.to_toml()) == config
    assert parse_config(default_config().to_toml()) == default_config()


@pytest.mark.parametrize(("text", "message"), [
    ("[targets]\ndiameter = -0.1\n", "targets.diameter: must be greater than 0 (got -0.1)"),
    ("[targets]\ndiamter = 0.1\n",
     "targets.diamter: unknown key; allowed: preset, distances, diameter, ball_diameter"),
    ("colour = 1\n", "colour: unknown key; allowed: name, slug, conditions"),
    ('max_iterations = "many"\n', 'max_iterations: must be a valid integer'),
    ("max_iterations = 0\n", "max_iterations: must be greater than or equal to 1 (got 0)"),
    ('conditions = ["stars"]\n', "conditions[0]: must be 'exact', 'unsigned' or 'signed'"),
    ("conditions = []\n", "conditions: must have at least 1 item(s)"),
    ('conditions = ["signed", "signed"]\n', "conditions: each condition at most once"),
    ("[targets]\ndistances = [2.4, -3.0]\n",
     "targets.distances[1]: must be greater than 0 (got -3.0)"),
    ('[targets]\npreset = "moon"\n', "targets.preset: must be 'simulation' or 'real'"),
    ("[power]\nsigma_w = [1, -2]\n", "power.sigma_w: must be a number ≥ 0, or a list of them"),
    ('[power]\ntie_break = "random"\n', "power.tie_break: must be 'newest' or 'oldest'"),
    ('[throw]\nmode = "teleport"\n', "throw.mode: must be 'kinematic' or 'dynamic'"),
    ("[raters.unsigned]\nborders = [0.5, 0.3, 1.0]\n", "raters.unsigned.borders: must increase"),
    ("[raters.unsigned]\nborders = [0.5, 0.3]\n", "raters.unsigned.borders[2]: required"),
    ("[raters.signed]\nshort_border = 0.01\n", "raters.signed: borders must lie beyond"),
    ("[raters.relative]\nnoise = -1\n", "raters.relative.noise: must be greater than or equal"),
    ('slug = "Bad Slug"\n', "slug: must match pattern"),
    ("targets = 3\n", "targets: must be a valid dictionary"),
    ("[dmp]\nn_kernels = 2.5\n", "dmp.n_kernels: must be a valid integer"),
    ('external_id_params = ["PROLIFIC PID"]\n', "external_id_params[0]: must match pattern"),
    ('[view]\nlanding_inset = "yes"\n', 'view.landing_inset: must be a valid boolean (got "yes")'),
    ("[view]\nlanding_inset = 1\n", "view.landing_inset: must be a valid boolean (got 1)"),
    ("[view]\ninset = true\n", "view.inset: unknown key; allowed: camera, landing_inset"),
    ('[view]\ncamera = "orbit"\n', "view.camera: must be 'follow' or 'fixed' (got \"orbit\")"),
    ("[view]\ncamera = true\n", "view.camera: must be 'follow' or 'fixed' (got true)"),
])
def test_bad_values_name_the_field_and_the_reason(text: str, message: str) -> None:
    with pytest.raises(ConfigError) as raised:
        parse_config(text)
    assert any(problem.startswith(message) for problem in raised.value.problems), \
        raised.value.problems
    assert message in str(raised.value)


def test_every_problem_is_reported_at_once() -> None:
    with pytest.raises(ConfigError) as raised:
        parse_config("max_iterations = -1\n[targets]\ndiameter = 0\n[dmp]\nalpha_x = -2\n")
    assert [p.split(":")[0] for p in raised.value.problems] == [
        "max_iterations", "targets.diameter", "dmp.alpha_x"]


def test_bad_toml_syntax_gives_line_and_column(tmp_path: Path) -> None:
    path = tmp_path / "broken.toml"
    path.write_text('name = "ok"\n[power\nn_best = 3\n')
    with pytest.raises(ConfigError, match=r"broken\.toml:\n  invalid TOML: .*line 2, column 7"):
        load_config(path)


def test_a_missing_file_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "nowhere.toml")


def test_config_builds_learners_and_raters() -> None:
    config = parse_config("[power]\nsigma_w = 2.0\nsigma_g = 0.02\nn_best = 4\nseed = 11\n"
                          "[raters.signed]\nnoise = 0.0\n")
    layout = ParameterLayout(n_joints=2, n_kernels=3)
    learner = config.power.learner(np.zeros(layout.size), layout, config.power.seed_for_run(0))
    assert learner.n_best == 4 and learner.sigma[layout.w].tolist() == [2.0] * 6
    same_seed = parse_config("[power]\nseed = 11\n")
    assert config.power.seed_for_run(0) == same_seed.power.seed_for_run(0)
    assert config.power.seed_for_run(0) != config.power.seed_for_run(1)
    assert 0 <= config.power.seed_for_run(5) < 2**63
    assert isinstance(config.rater("unsigned", 1), StarRater)
    signed = config.rater("signed", 1)
    assert isinstance(signed, SignedRater) and signed.rate(-0.3, 0.0) == "short"
    assert isinstance(config.rater("exact", 1), ExactSensor)
    relative = config.rater("signed", 1, relative=True)
    assert isinstance(relative, RelativeRater) and relative.reward_type == "signed"
    with pytest.raises(ValueError, match="unsigned or signed"):
        config.rater("exact", relative=True)
    assert config.reward("exact", 0.2) == pytest.approx(np.exp(-1))  # default scale 0.2 m
    assert config.reward("signed", "too_short") == -1 / 3

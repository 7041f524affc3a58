"""The parameter spec: one declaration drives YAML, nav2 files, --set and validation."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from prism_loc import params as P
from prism_loc.backends import BACKENDS, backend_spec
from prism_loc.errors import UserError
from prism_loc.laser2d.params import load_laser2d_params

PLUGIN_ALIASES = {"nav2_amcl::OmniMotionModel": "omni"}


@dataclass(frozen=True)
class Toy:
    """A small spec with one parameter of every kind, nav2 aliases and a nested nav2 key."""

    rotation_noise: float = P.param(
        0.2, doc="rotation from rotation", group="motion", low=0.0, high=1.0, step=0.01, nav2="alpha1"
    )
    particles: int = P.param(500, doc="particles", group="filter", low=10, high=10000, step=10, nav2="max_particles")
    broadcast: bool = P.param(True, doc="publish TF", group="frames", nav2="tf_broadcast")
    model: str = P.param(
        "diff", doc="motion model", group="motion", choices=("diff", "omni"), choice_aliases=PLUGIN_ALIASES
    )
    frame: str = P.param("map", doc="global frame", group="frames", nav2="global_frame_id")
    start_x: float = P.param(
        0.0, doc="initial x", group="init", unit="m", low=-100.0, high=100.0, step=0.1, nav2="initial_pose.x"
    )
    quiet: bool = P.param(False, doc="no alias", group="misc")


def test_spec_lists_every_field_with_its_declaration():
    infos = P.spec(Toy)
    assert [i.name for i in infos] == ["rotation_noise", "particles", "broadcast", "model", "frame", "start_x", "quiet"]
    assert [i.kind for i in infos] == ["float", "int", "bool", "choice", "str", "float", "bool"]
    start_x = infos[5]
    assert (start_x.low, start_x.high, start_x.step, start_x.unit, start_x.nav2) == (
        -100.0,
        100.0,
        0.1,
        "m",
        "initial_pose.x",
    )
    assert start_x.names == ("start_x", "initial_pose.x") and infos[6].names == ("quiet",)
    assert P.spec(Toy()) == infos  # class or instance


def test_param_declarations_are_checked():
    with pytest.raises(TypeError, match="numeric parameters need low, high and step"):
        P.param(1.0, doc="d", group="g")
    with pytest.raises(TypeError, match="unsupported parameter default"):
        P.param([1], doc="d", group="g")


def test_our_names_and_nav2_aliases_load_alike():
    ours = P.from_mapping(Toy, {"rotation_noise": 0.3, "particles": 2000, "frame": "world"})
    theirs = P.from_mapping(Toy, {"alpha1": 0.3, "max_particles": 2000, "global_frame_id": "world"})
    assert ours == theirs == Toy(rotation_noise=0.3, particles=2000, frame="world")
    assert P.from_mapping(Toy, {"model": "nav2_amcl::OmniMotionModel"}).model == "omni"


def test_nested_nav2_keys_are_joined_with_dots():
    assert P.from_mapping(Toy, {"initial_pose": {"x": 2.5}}).start_x == 2.5
    assert P.from_mapping(Toy, {"initial_pose.x": -1}).start_x == -1.0


def test_unknown_keys_are_named_with_a_suggestion():
    with pytest.raises(UserError) as caught:
        P.from_mapping(Toy, {"alpah1": 0.1, "zzz": 1, "initial_pose": {"q": 0}}, source="p.yaml")
    assert str(caught.value) == (
        "p.yaml: unknown parameter(s) alpah1 (did you mean alpha1?), initial_pose.q (did you mean initial_pose.x?), zzz for Toy"
    )
    assert P.from_mapping(Toy, {"use_sim_time": True}, ignored=frozenset({"use_sim_time"})) == Toy()


@pytest.mark.parametrize(
    ("mapping", "message"),
    [
        ({"alpha1": 1.5}, "p.yaml: alpha1 (rotation_noise): 1.5 is outside [0.0, 1.0]"),
        ({"rotation_noise": -0.1}, "p.yaml: rotation_noise: -0.1 is outside [0.0, 1.0]"),
        ({"rotation_noise": float("nan")}, "p.yaml: rotation_noise: nan is outside [0.0, 1.0]"),
        ({"start_x": 1e3}, "p.yaml: start_x: 1000.0 is outside [-100.0, 100.0] m"),
        ({"particles": 5}, "p.yaml: particles: 5 is outside [10, 10000]"),
        ({"particles": 1e300}, "p.yaml: particles: 1e+300 is outside [10, 10000]"),
        ({"particles": 20.5}, "p.yaml: particles: expected an integer, got 20.5"),
        ({"particles": True}, "p.yaml: particles: expected an integer, got True"),
        ({"rotation_noise": "abc"}, "p.yaml: rotation_noise: expected a number, got 'abc'"),
        ({"broadcast": "maybe"}, "p.yaml: broadcast: expected true or false, got 'maybe'"),
        ({"broadcast": 2}, "p.yaml: broadcast: expected true or false, got 2"),
        ({"model": "tank"}, "p.yaml: model: expected one of diff, omni, got 'tank'"),
        ({"frame": 5}, "p.yaml: frame: expected a string, got 5"),
        ({"alpha1": 0.1, "rotation_noise": 0.2}, "p.yaml: alpha1 and rotation_noise both set rotation_noise"),
    ],
)
def test_bad_values_are_named(mapping, message):
    with pytest.raises(UserError) as caught:
        P.from_mapping(Toy, mapping, source="p.yaml")
    assert str(caught.value).startswith(message)


def test_accepted_spellings():
    loaded = P.from_mapping(Toy, {"particles": 20.0, "rotation_noise": "0.5", "broadcast": "no", "quiet": 1})
    assert (loaded.particles, loaded.rotation_noise, loaded.broadcast, loaded.quiet) == (20, 0.5, False, True)
    assert isinstance(loaded.particles, int)


def test_validate_checks_an_instance():
    P.validate(Toy())
    with pytest.raises(UserError, match=r"^here: particles: 3 is outside \[10, 10000\]$"):
        P.validate(Toy(particles=3), source="here")


def test_our_yaml_dump_then_load_is_the_identity(tmp_path):
    params = Toy(rotation_noise=0.35, particles=1230, broadcast=False, model="omni", frame="123", start_x=-7.25)
    path = tmp_path / "params.yaml"
    P.dump_yaml(params, path, backend="toy")
    assert path.read_text().startswith("backend: toy\nparams:\n  rotation_noise: 0.35\n")
    assert P.load_yaml(Toy, path, backend="toy") == params
    with pytest.raises(UserError, match=r"params\.yaml: backend: file is for 'toy', expected 'other'"):
        P.load_yaml(Toy, path, backend="other")


def test_nav2_dump_then_load_is_the_identity_for_aliased_fields(tmp_path):
    params = Toy(rotation_noise=0.35, particles=1230, start_x=-7.25)
    path = tmp_path / "nav2.yaml"
    P.dump_nav2_yaml(params, path, nav2_node="amcl")
    text = path.read_text()
    assert "amcl:\n  ros__parameters:\n    alpha1: 0.35\n" in text and "initial_pose:\n      x: -7.25\n" in text
    assert "quiet" not in text and "model" not in text  # no nav2 name: not written
    assert P.load_yaml(Toy, path, backend="toy", nav2_node="amcl") == params


def test_nav2_params_file(tmp_path):
    path = tmp_path / "nav2_params.yaml"
    path.write_text(
        "amcl:\n  ros__parameters:\n    use_sim_time: true\n    alpha1: 0.4\n    max_particles: 3000\n"
        "    initial_pose:\n      x: 1.5\n"
        "map_server:\n  ros__parameters:\n    yaml_filename: map.yaml\n"  # another node: ignored
    )
    loaded = P.load_yaml(Toy, path, backend="toy", ignored=frozenset({"use_sim_time"}), nav2_node="amcl")
    assert loaded == Toy(rotation_noise=0.4, particles=3000, start_x=1.5)
    with pytest.raises(UserError, match=r"nav2_params\.yaml: unknown parameter\(s\) use_sim_time for Toy"):
        P.load_yaml(Toy, path, backend="toy", nav2_node="amcl")
    for node in ("/amcl", "/**"):  # rclcpp's other spellings of the node name
        path.write_text(f"{node}:\n  ros__parameters:\n    alpha1: 0.6\n")
        assert P.load_yaml(Toy, path, backend="toy", nav2_node="amcl").rotation_noise == 0.6
    path.write_text("amcl:\n  params:\n    alpha1: 0.6\n")
    with pytest.raises(UserError, match=r"nav2_params\.yaml: amcl: expected ros__parameters"):
        P.load_yaml(Toy, path, backend="toy", nav2_node="amcl")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        # the message gives PyYAML's problem and where, not its context line "while parsing a flow node"
        (
            "a: [\n",
            "not valid YAML (ParserError: expected the node content, but found '<stream end>' at line 2, column 1)",
        ),
        ("- 1\n- 2\n", "expected a mapping of parameters at the top level"),
        ("backend: toy\nparams: {}\nextra: 1\n", "unknown top-level key(s) extra; expected backend and params"),
        ("backend: toy\nparams: [1]\n", "expected a mapping of parameter names to values, got list"),
        # `backend:` makes it our file even without `params:`, so a parameter beside it is misplaced
        ("backend: toy\nalpha1: 0.5\n", "unknown top-level key(s) alpha1; expected backend and params"),
        ("backend: ndt3d\n", "backend: file is for 'ndt3d', expected 'toy'"),
    ],
)
def test_bad_files_are_named(tmp_path, text, message):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(UserError) as caught:
        P.load_yaml(Toy, path, backend="toy")
    assert str(caught.value) == f"{path}: {message}"


def test_missing_and_empty_files(tmp_path):
    with pytest.raises(UserError, match=r"none\.yaml: parameter file not found"):
        P.load_yaml(Toy, tmp_path / "none.yaml", backend="toy")
    (tmp_path / "empty.yaml").write_text("")
    assert P.load_yaml(Toy, tmp_path / "empty.yaml", backend="toy") == Toy()
    (tmp_path / "flat.yaml").write_text("alpha1: 0.9\n")  # a bare mapping of parameters
    assert P.load_yaml(Toy, tmp_path / "flat.yaml", backend="toy").rotation_noise == 0.9
    (tmp_path / "backend_only.yaml").write_text("backend: toy\n")  # ours with no params: every default
    assert P.load_yaml(Toy, tmp_path / "backend_only.yaml", backend="toy") == Toy()


def test_set_parses_yaml_scalars_by_the_parameter_kind():
    changed = P.with_overrides(
        Toy(),
        ["alpha1=0.3", "particles = 1e3", "broadcast=off", "quiet=1", "initial_pose.x=-2", "frame=123", "model=omni"],
    )
    assert changed == Toy(
        rotation_noise=0.3, particles=1000, broadcast=False, quiet=True, start_x=-2.0, frame="123", model="omni"
    )
    assert P.with_overrides(Toy(), ["frame=true"]).frame == "true"  # a string parameter takes the text as it is


@pytest.mark.parametrize(
    ("assignment", "message"),
    [
        ("alpha1", "--set 'alpha1': expected key=value"),
        ("=3", "--set '=3': expected key=value"),
        ("alpah1=0.3", "--set: unknown parameter alpah1 for Toy (did you mean alpha1?)"),
        ("alpha1=[1,", "--set: alpha1 (rotation_noise): expected a number, got '[1,'"),
        ("alpha1=2", "--set: alpha1 (rotation_noise): 2 is outside [0.0, 1.0]"),
    ],
)
def test_set_errors(assignment, message):
    with pytest.raises(UserError) as caught:
        P.with_overrides(Toy(), [assignment])
    assert str(caught.value) == message


def test_replace_validates_and_keeps_the_rest():
    changed = P.replace(Toy(particles=700), max_particles=900)
    assert changed == Toy(particles=900)
    with pytest.raises(UserError, match=r"^gui: particles: 1 is outside"):
        P.replace(Toy(), source="gui", particles=1)


@dataclass(frozen=True)
class Tuned:
    """One parameter whose default departs from nav2's on purpose, one that keeps nav2's."""

    model: str = P.param(
        "prob", doc="model", group="sensor", nav2="laser_model_type", choices=("prob", "cubes"), nav2_default="cubes"
    )
    beams: int = P.param(60, doc="beams", group="sensor", low=1, high=720, step=1, nav2="max_beams")


def test_nav2_defaults_restore_nav2_where_ours_differ():
    infos = {i.name: i for i in P.spec(Tuned)}
    assert infos["model"].differs_from_nav2 and not infos["beams"].differs_from_nav2
    assert P.nav2_defaults(Tuned) == Tuned(model="cubes", beams=60)
    with pytest.raises(TypeError, match="nav2_default needs the nav2 name"):
        P.param(1, doc="d", group="g", low=0, high=2, step=1, nav2_default=2)


def test_laser2d_departs_from_nav2_defaults_only_where_documented():
    from prism_loc.laser2d.params import Laser2dParams

    # The deliberate departures (README, "Differences from nav2_amcl"): nav2's sum-of-cubes likelihood_field tracks
    # the sample drive at 0.07 m mean error, likelihood_field_prob at 0.02 m; max_beams and sigma_hit were chosen on
    # the accuracy matrix (tests/test_laser2d_matrix.py), the update at every scan (update_min_d / _a 0) on the real
    # logs (tests/test_laser2d_real_logs.py), with every alpha back at nav2's 0.2 there. Any other is a bug.
    departures = {i.name: (i.default, i.nav2_default) for i in P.spec(Laser2dParams) if i.differs_from_nav2}
    assert departures == {
        "laser_model_type": ("likelihood_field_prob", "likelihood_field"),
        "update_min_d": (0.0, 0.25),
        "update_min_a": (0.0, 0.2),
        "max_beams": (240, 60),
        "sigma_hit": (0.1, 0.2),
    }
    assert P.nav2_defaults(Laser2dParams).laser_model_type == "likelihood_field"


def test_a_file_with_several_problems_names_every_one(tmp_path):
    path = tmp_path / "nav2.yaml"
    path.write_text(
        "amcl:\n  ros__parameters:\n    alpha9: 1.0\n    sigma_hitt: 0.2\n    max_particles: -5\n    z_hit: 7\n"
    )
    with pytest.raises(UserError) as refused:
        load_laser2d_params(path)
    assert str(refused.value) == (
        f"{path}: 3 problems: max_particles: -5 is outside [1, 1000000]; z_hit: 7 is outside [0.0, 1.0]; "
        "unknown parameter(s) alpha9 (did you mean alpha5?), sigma_hitt (did you mean sigma_hit?) for Laser2dParams"
    )


def _out_of_range_values(info):
    """Values just outside a field's declaration: one step beyond each end, an unknown choice, a non-bool, a non-str."""
    if info.kind in ("int", "float"):
        step = info.step if info.kind == "float" else 1
        return [info.low - step, info.high + step]
    if info.kind == "choice":
        return ["no_such_choice"]
    if info.kind == "bool":
        return ["maybe"]
    return [12]  # str fields reject non-strings


@pytest.mark.parametrize("backend", sorted(BACKENDS))
def test_every_out_of_range_value_of_every_backend_spec_is_rejected_naming_the_field(backend):
    params_type = backend_spec(backend).Params
    defaults = params_type()
    checked = 0
    for info in P.spec(params_type):
        for value in _out_of_range_values(info):
            with pytest.raises(UserError, match=rf"\b{info.name}\b"):
                P.replace(defaults, **{info.name: value})
            checked += 1
    assert checked >= len(P.spec(params_type))

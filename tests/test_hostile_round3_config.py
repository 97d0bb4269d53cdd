"""Hostile input, round three (issue 24), configuration ranges and downloads: every numeric
parameter is finite and bounded where the configuration is built (vprbench.params), the matcher's
lengths are bounded by the dataset before the run folder exists (engine/preflight.py), and
``--mirror`` must be a URL. Each test failed on the code before the fix."""
import dataclasses
import re
import tracemalloc
import typing

import pytest
from test_runner import make_route

from vprbench.cli import main
from vprbench.engine.config import MetricsConfig, RunConfig, build_config
from vprbench.errors import ConfigError, DatasetError
from vprbench.params import Range
from vprbench.plugins.dataset_registry import dataset_config, layouts, named_kinds
from vprbench.plugins.method import make_config
from vprbench.plugins.method_registry import create_method, list_methods, method_class, method_source
from vprbench.scoring.matching import SeqSLAMConfig


@pytest.fixture
def route(tmp_path):
    return make_route(tmp_path / "route", conditions=("dawn", "dusk"), n=40)


def run_main(route, out, *sets):
    args = ["run", "--methods", "seqslam-sad", "--datasets", str(route), "--out", str(out), "--run-id", "r",
            "--set", "dataset.tolerance=1"]
    for s in sets:
        args += ["--set", s]
    return main(args)


# ------------------------------------------------------------ item 11: matcher ranges
@pytest.mark.parametrize("line,match", [
    ("ds = 1e20", "matcher.ds=1e+20 is not an integer in range 1..1000000000"),
    ("r_window = 1e20", "matcher.r_window=1e+20 is not an integer in range 0..2000000000"),
    ("contrast_window = 1e20", "matcher.contrast_window=1e+20 is not an integer in range 1..2000000000"),
    ("block_size = 1e20", "matcher.block_size=1e+20 is not an integer in range 1..1000000000"),
    ("v_max = inf", "matcher.v_max=inf is not a finite number"),
    ("v_min = -inf", "matcher.v_min=-inf is not a finite number"),
    ("v_max = 1e300", "matcher.v_max=1e+300 must be <= 1000000"),
])
def test_toml_matcher_values_beyond_any_range_are_one_line(tmp_path, line, match):
    toml = tmp_path / "run.toml"
    toml.write_text(f"[matcher]\n{line}\n")
    with pytest.raises(ConfigError, match=match.replace("+", r"\+")):
        build_config(str(toml))


@pytest.mark.parametrize("item,match", [
    ("matcher.ds=100000000000000000000", "matcher.ds='100000000000000000000' is not an integer in range 1..1000000000"),
    ("matcher.v_max=inf", "matcher.v_max='inf' is not a finite number; e.g. --set matcher.v_max=1.2"),
    ("matcher.v_step=-inf", "matcher.v_step='-inf' is not a finite number"),
])
def test_cli_matcher_values_beyond_any_range_are_one_line(item, match):
    with pytest.raises(ConfigError, match=match):
        build_config(None, [item])


def test_huge_ds_is_counted_not_listed_when_the_config_is_built():
    """ds=1e8 used to list its 4·10⁷ trajectory lengths (320 MB) before preflight refused it."""
    tracemalloc.start()
    try:
        cfg = SeqSLAMConfig(ds=10**8)
        big = SeqSLAMConfig(ds=10**9, v_max=10**6)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 1_000_000
    assert (cfg.max_move(), big.max_move()) == (120_000_000, 10**15)


def test_stepped_speeds_with_a_vanishing_step_are_refused():
    with pytest.raises(ConfigError, match=r"matcher.v_step=1e-300 makes .* speeds from v_min=0.8 to v_max=1.2; "
                                          r"at most 100,000: raise v_step, or --set matcher.speeds=integer"):
        SeqSLAMConfig(speeds="stepped", v_step=1e-300)
    assert SeqSLAMConfig(speeds="stepped").moves().tolist() == [8, 9, 10, 11, 12]  # unchanged


@pytest.mark.parametrize("sets,match", [
    (["matcher.r_window=100000000"], "matcher.r_window=100000000 is wider than the references: dataset 'route': "
                                     "the test split of 'dawn' has 40 references, and ±r_window/2 covers all of them "
                                     "at 82; lower --set matcher.r_window=… (at most 82)"),
    (["matcher.contrast_window=100000000"], "matcher.contrast_window=100000000 is wider than the references"),
    (["matcher.ds=2", "matcher.v_max=1000"], "matcher.v_max=1000 makes trajectories of 2,000 references (v_max·ds), "
                                             "but dataset 'route': the test split of 'dawn' has 40 references (a "
                                             "trajectory past the last one is never scored); lower --set "
                                             "matcher.v_max=… (at most 22 with ds=2)"),
])
def test_matcher_lengths_beyond_the_dataset_are_refused_before_the_run_folder(route, tmp_path, capsys, sets, match):
    assert run_main(route, tmp_path / "out", *sets) == 2
    assert match in capsys.readouterr().err
    assert not (tmp_path / "out" / "r").exists()


def test_the_widest_accepted_windows_still_run(route, tmp_path):
    assert run_main(route, tmp_path / "out", "matcher.r_window=82", "matcher.contrast_window=82") == 0


# ------------------------------------------------------------ item 12: method sizes
@pytest.mark.parametrize("params,match", [
    ({"patch": 0}, "seqslam-sad.patch=0 must be >= 1"),
    ({"width": 0}, "seqslam-sad.width=0 must be >= 1"),
    ({"height": -8}, "seqslam-sad.height=-8 must be >= 1"),
    ({"width": 1e20}, "seqslam-sad.width=1e+20 is not an integer in range 1..8192"),
])
def test_seqslam_sad_sizes_are_checked(params, match):
    with pytest.raises(ConfigError, match=match.replace("+", r"\+")):
        create_method("seqslam-sad", params)


def test_seqslam_sad_width_zero_is_refused_before_the_run_folder(route, tmp_path, capsys):
    assert run_main(route, tmp_path / "out", "seqslam-sad.width=0") == 2
    assert "seqslam-sad.width=0 must be >= 1; e.g. --set seqslam-sad.width=64" in capsys.readouterr().err
    assert not (tmp_path / "out" / "r").exists()


@pytest.mark.parametrize("name", ["vgg16", "effnet-lite0", "netvlad", "cosplace", "eigenplaces", "salad", "megaloc",
                                  "anyloc", "boq", "mixvpr"])
def test_pretrained_methods_sizes_are_checked(name):
    cls = method_class(name).config_class
    fields = {f.name for f in dataclasses.fields(cls)}
    for key in ("width", "height", "batch_size"):
        if key in fields:
            with pytest.raises(ConfigError, match=f"{name}.{key}=0 must be >= 1"):
                make_config(cls, {key: 0}, name)
    with pytest.raises(ConfigError, match=f"{name}.batch_size=100000 must be <= 65536"):
        make_config(cls, {"batch_size": 100000}, name)


# ------------------------------------------------------------ the same family, further
@pytest.mark.parametrize("kind,params,match", [
    ("synthetic-seasons", {"native_cache_mb": 1e308}, "native_cache_mb=1e+308 must be <= 1073741824"),
    ("synthetic-seasons", {"viewpoint_scale": 1e300}, "viewpoint_scale=1e+300 must be <= 100"),
    ("synthetic-seasons", {"spacing_m": float("inf")}, "spacing_m=inf is not a finite number"),
    ("synthetic-seasons", {"test_frames": 1e20}, "test_frames=1e+20 is not an integer in range 1..1000000000"),
])
def test_dataset_parameters_are_finite_and_bounded(kind, params, match):
    with pytest.raises(DatasetError, match=re.escape(match)):
        dataset_config(kind, params)


@pytest.mark.parametrize("name,key,value,match", [
    ("mdfl", "adv_hidden", "100000000000000000000", "mdfl.adv_hidden='100000000000000000000' is not an integer in "
                                                     "range 0..65536"),
    ("mdfl", "epochs", 1e20, "mdfl.epochs=1e+20 is not an integer in range 1..1000000"),
    ("cnn-gem", "descriptor_dim", 10**30, "cnn-gem.descriptor_dim=1000000000000000000000000000000 is not an integer "
                                          "in range 2..1048576"),
    ("bigan", "betas", "0.5,inf", "bigan.betas='0.5,inf' has an item that is not a finite number"),
    ("bigan", "betas", "0.5,1.5", "bigan.betas=(0.5, 1.5) has an item 1.5 that must be < 1"),
])
def test_learned_methods_sizes_and_items_are_bounded(name, key, value, match):
    with pytest.raises(ConfigError, match=re.escape(match)):
        make_config(method_class(name).config_class, {key: value}, name)


def test_recall_at_beyond_int64_is_one_line():
    with pytest.raises(ConfigError, match=re.escape("metrics.recall_at='100000000000000000000' has an item that is "
                                                    "not an integer in range 1..1000000000")):
        build_config(None, ["metrics.recall_at=100000000000000000000"])


@pytest.mark.parametrize("mirror,match", [
    ("/tmp/nowhere", "--mirror '/tmp/nowhere' is not an http(s):// or file:// URL; give e.g. --mirror "
                     "https://HOST/PATH or --mirror file:///ABSOLUTE/FOLDER (for the folder '/tmp/nowhere': "
                     "--mirror file:///tmp/nowhere)"),
    ("ftp://example.org/vpr", "--mirror 'ftp://example.org/vpr' is not an http(s):// or file:// URL"),
    ("https://", "--mirror 'https://' is not an http(s):// or file:// URL"),
])
def test_a_mirror_that_is_not_a_url_is_one_line(tmp_path, monkeypatch, capsys, mirror, match):
    monkeypatch.setenv("VPRBENCH_DATA_ROOT", str(tmp_path / "data"))
    assert main(["datasets", "download", "gardens-point", "--mirror", mirror, "--sha256", "0" * 64]) == 2
    assert match in capsys.readouterr().err
    assert not (tmp_path / "data" / ".downloads").exists()


def test_retries_out_of_range_is_one_line(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("VPRBENCH_DATA_ROOT", str(tmp_path / "data"))
    assert main(["datasets", "download", "gardens-point", "--retries", "-1"]) == 2
    assert "--retries -1: give the reconnections after a cut connection, 0 to 100" in capsys.readouterr().err


# ------------------------------------------------------------ the declarative mechanism
def _numeric_fields():
    classes = {"matcher": SeqSLAMConfig, "metrics": MetricsConfig, "run": RunConfig}
    for name in [n for n in list_methods() if method_source(n) == "built-in"]:  # not a test's plugin
        cls = getattr(method_class(name), "config_class", None)
        if cls is not None and dataclasses.is_dataclass(cls):
            classes[name] = cls
    for kind in [*named_kinds().values(), *(layout.kind for layout in layouts())]:
        classes[f"dataset {kind.name}"] = kind.resolve("config")
    for owner, cls in classes.items():
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            kinds = _leaf_types(hints[f.name])
            if kinds & {int, float}:
                yield owner, f, kinds


def _leaf_types(tp):
    args = typing.get_args(tp)
    if typing.get_origin(tp) is typing.Literal:
        return set()
    return set().union(*map(_leaf_types, args)) if args else {tp}


def test_every_numeric_parameter_of_every_built_in_config_declares_its_range():
    """Integers: a lower and an upper bound (a float such as 1e20 is then 'not an integer in range');
    floats: a lower bound (every float parameter must also be finite, vprbench.params)."""
    missing = []
    for owner, f, kinds in _numeric_fields():
        rng = f.metadata.get("range") if f.metadata else None
        lower = rng is not None and (rng.ge is not None or rng.gt is not None)
        upper = rng is not None and (rng.le is not None or rng.lt is not None)
        if not lower or (int in kinds and not upper):
            missing.append(f"{owner}.{f.name}")
    assert not missing, missing


def test_range_int_span():
    assert Range(ge=1, le=10).int_span() == (1, 10)
    assert Range(gt=0, lt=5).int_span() == (1, 4)
    assert Range().int_span() == (-(2**63), 2**63 - 1)

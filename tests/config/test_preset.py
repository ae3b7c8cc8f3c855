"""Presets: the method page's values, strict loading, --set overrides, --no-refine."""

from __future__ import annotations

import pytest

from otas_logs.config import load_preset, preset_names
from otas_logs.errors import PipelineConfigError

PAPER_PRESETS = ("small", "large", "spatial", "orfd", "tartanair", "rellis")


def test_every_preset_is_there():
    assert set(preset_names()) >= set(PAPER_PRESETS)


@pytest.mark.parametrize(
    ("name", "d", "k", "c_r", "refiner"),
    [
        ("small", 16, 24, 12, "sam2.1_hiera_t"),
        ("large", 32, 4, 4, "sam2.1_hiera_l"),
        ("spatial", 64, 12, 24, "none"),  # the paper's k and C_r for OTAS Spatial
        ("orfd", 16, 4, 4, "sam2.1_hiera_t"),
        ("tartanair", 64, 30, 30, "none"),
        ("rellis", 64, 24, 24, "none"),
    ],
)
def test_presets_carry_the_papers_values(name, d, k, c_r, refiner):
    p = load_preset(name)
    assert (p.alignment.grid_size, p.alignment.clusters, p.alignment.pca_components) == (d, k, c_r)
    assert p.refine.refiner == refiner
    assert p.encoders.vision == "dinov2_vits14_reg4" and p.encoders.vision_size_px == 224
    assert p.encoders.language == "clip_vitb16_openai"
    assert p.prompts.normalization == "minmax"


@pytest.mark.parametrize("name", PAPER_PRESETS)
def test_paper_presets_compute_what_the_reference_computes(name):
    """docs/parity.md: the reference code's choice is the default of every paper preset."""
    p = load_preset(name)
    e, a = p.encoders, p.alignment
    assert (e.resize, e.dino_pos_embed, e.clip_grid, e.clip_normalization) == (
        "bilinear",
        "offset",
        "floor",
        "imagenet",
    )
    assert (a.clip_lookup, a.kmeans, a.kmeans_iterations, a.kmeans_tolerance, a.seed) == (
        "floor",
        "torch",
        300,
        1e-4,
        0,
    )
    assert p.prompts.mask_upsampling == "nearest" and p.prompts.min_range == 0.05
    assert p.refine.mask_prompt == "continuous" and p.refine.mask_logit == 10.0  # the paper's prompt
    assert p.refine.precision == "fp32" and e.clip_weights == "fp32"  # SAM as the reference; method.md
    assert (a.pca_solver, a.token_normalization) == ("covariance", "native")  # rows 10 and 8
    if p.spatial is not None:
        s = p.spatial
        assert (s.position_weight, s.position_mode, s.window) == (1.0, "direction", 0)
        assert (s.voxel_position, s.voxel_origin, s.voxel_size_m) == ("centroid", "min_bound", 0.5)


def test_the_dataclass_defaults_are_the_reference_choices_too():
    from otas_logs.config.preset import AlignmentConfig, EncoderConfig, RefineConfig, SpatialConfig

    assert EncoderConfig().clip_normalization == "imagenet" and EncoderConfig().dino_pos_embed == "offset"
    assert AlignmentConfig(grid_size=16, clusters=4, pca_components=4).clip_lookup == "floor"
    assert RefineConfig().mask_prompt == "continuous"
    assert SpatialConfig().position_weight == 1.0 and SpatialConfig().max_depth_m == 100.0


def test_the_rellis_preset_runs_clip_at_its_native_grid():
    p = load_preset("rellis")
    assert p.encoders.language_short_side_px == 1024  # 1024 x 1024 input -> 64 x 64 CLIP patches
    assert p.prompts.threshold == 0.8


def test_the_alternatives_are_named_options_and_others_are_refused():
    p = load_preset(
        "small",
        [
            "encoders.resize=bicubic",
            "encoders.dino_pos_embed=exact",
            "encoders.clip_grid=round",
            "encoders.clip_normalization=clip",
            'alignment.clip_lookup="nearest-exact"',
            "alignment.kmeans=sklearn",
            "prompts.mask_upsampling=bilinear",
            "refine.mask_prompt=binary_cells",
        ],
    )
    assert (p.encoders.resize, p.encoders.clip_grid, p.alignment.kmeans) == ("bicubic", "round", "sklearn")
    assert load_preset("small", ["refine.mask_prompt=binary_mask"]).refine.mask_prompt == "binary_mask"
    s = load_preset("spatial", ["spatial.voxel_position=centre", "spatial.voxel_origin=world"]).spatial
    assert (s.voxel_position, s.voxel_origin) == ("centre", "world")
    with pytest.raises(
        PipelineConfigError,
        match=r"`overrides` refine\.mask_prompt=points: refine\.mask_prompt must be "
        r"'continuous', 'binary_cells' or 'binary_mask', got 'points'",
    ):
        load_preset("small", ["refine.mask_prompt=points"])
    with pytest.raises(PipelineConfigError, match=r"encoders\.clip_grid must be 'floor' or 'round'"):
        load_preset("small", ["encoders.clip_grid=5"])
    with pytest.raises(PipelineConfigError, match=r"spatial\.window must be 0"):
        load_preset("spatial", ["spatial.window=-1"])
    with pytest.raises(PipelineConfigError, match=r"kmeans_tolerance must not be negative"):
        load_preset("small", ["alignment.kmeans_tolerance=-1"])


def test_dataset_presets_carry_their_prompts_and_ranges():
    orfd = load_preset("orfd")
    assert orfd.prompts.positive == ("gravel", "road", "dirt")
    assert orfd.prompts.negative == ("sky", "grass", "forest")
    assert orfd.prompts.threshold == 0.5
    tartan = load_preset("tartanair")
    assert tartan.prompts.positive == ("tree", "bush", "vegetation")
    assert tartan.prompts.negative == ("sky", "stone", "object")
    assert tartan.spatial.max_depth_m == 150.0
    assert load_preset("spatial").spatial.voxel_size_m == 0.5
    assert load_preset("spatial").spatial.max_depth_m == 100.0  # the reference's spatial_max_depth


def _write(tmp_path, text):
    path = tmp_path / "mine.toml"
    path.write_text(text)
    return path


def test_unknown_keys_are_errors_naming_file_and_key(tmp_path):
    path = _write(
        tmp_path, 'name = "x"\n[alignment]\ngrid_size = 8\nclusters = 4\npca_components = 4\nclusterz = 3\n'
    )
    with pytest.raises(PipelineConfigError, match=r"mine\.toml: unknown key 'alignment\.clusterz'"):
        load_preset(str(path))
    path = _write(
        tmp_path, 'name = "x"\nextra = 1\n[alignment]\ngrid_size = 8\nclusters = 4\npca_components = 4\n'
    )
    with pytest.raises(PipelineConfigError, match="unknown key 'extra'"):
        load_preset(str(path))


def test_wrong_types_and_values_are_errors(tmp_path):
    base = 'name = "x"\n[alignment]\ngrid_size = {}\nclusters = 4\npca_components = 4\n'
    with pytest.raises(
        PipelineConfigError, match=r"mine\.toml: alignment\.grid_size must be an integer, got 'big'"
    ):
        load_preset(str(_write(tmp_path, base.format('"big"'))))
    with pytest.raises(PipelineConfigError, match="must be an integer, got True"):
        load_preset(str(_write(tmp_path, base.format("true"))))
    with pytest.raises(PipelineConfigError, match="clusters must not exceed"):
        load_preset(str(_write(tmp_path, base.format("1"))))
    with pytest.raises(PipelineConfigError, match="missing key 'alignment'"):
        load_preset(str(_write(tmp_path, 'name = "x"\n')))
    with pytest.raises(PipelineConfigError, match="not valid TOML"):
        load_preset(str(_write(tmp_path, "name = \n")))


def test_set_overrides_every_field_and_names_itself_in_errors():
    p = load_preset(
        "small", ["alignment.clusters=8", "prompts.positive=['road', 'gravel']", "prompts.template=a {}"]
    )
    assert p.alignment.clusters == 8
    assert p.prompts.positive == ("road", "gravel")
    assert p.prompts.template == "a {}"
    assert load_preset("small", ["prompts.threshold=1"]).prompts.threshold == 1.0  # ints are numbers
    with pytest.raises(
        PipelineConfigError, match=r"`overrides` alignment\.clusters=many: alignment\.clusters must be"
    ):
        load_preset("small", ["alignment.clusters=many"])
    with pytest.raises(PipelineConfigError, match=r"`overrides` alignment\.clusterz=3: unknown key"):
        load_preset("small", ["alignment.clusterz=3"])
    with pytest.raises(PipelineConfigError, match="expected KEY=VALUE"):
        load_preset("small", ["alignment.clusters"])
    with pytest.raises(PipelineConfigError, match=r"refine\.refiner must be one of"):
        load_preset("small", ["refine.refiner=sam3"])


def test_no_refine_drops_the_refiner_and_classes_load(tmp_path):
    assert load_preset("small", refine=False).refine.refiner == "none"
    path = _write(
        tmp_path,
        'name = "classes"\n[alignment]\ngrid_size = 16\nclusters = 8\npca_components = 8\n'
        '[prompts]\nnegative = ["thing"]\n'
        '[[prompts.classes]]\nname = "road"\nprompts = ["road", "gravel"]\n'
        '[[prompts.classes]]\nname = "tree"\nprompts = ["tree"]\nthreshold = 0.8\ncolor = [1, 2, 3]\n',
    )
    p = load_preset(str(path))
    assert [c.name for c in p.prompts.classes] == ["road", "tree"]
    assert p.prompts.classes[1].threshold == 0.8 and p.prompts.classes[0].threshold is None
    assert p.prompts.classes[1].color == (1, 2, 3)
    with pytest.raises(PipelineConfigError, match=r"color must be three integers"):
        load_preset(str(path), ["prompts.classes=[{name='a', prompts=['a'], color=[1, 2]}]"])
    with pytest.raises(PipelineConfigError, match="cannot be combined"):
        load_preset(str(path), ["prompts.positive=['x']"])


def test_unknown_preset_names_the_known_ones():
    with pytest.raises(PipelineConfigError, match=r"unknown preset 'tiny'.*small"):
        load_preset("tiny")


@pytest.mark.parametrize(
    ("setting", "message"),
    [
        ("prompts.threshold=nan", r"prompts\.threshold must be a finite number, got nan"),
        ("prompts.threshold=inf", r"prompts\.threshold must be a finite number, got inf"),
        ("prompts.absolute_threshold=-inf", r"prompts\.absolute_threshold must be a finite number, got -inf"),
        ("alignment.kmeans_tolerance=nan", r"alignment\.kmeans_tolerance must be a finite number, got nan"),
        ("alignment.kmeans_tolerance=-1", r"alignment\.kmeans_tolerance must not be negative, got -1\.0"),
        ("spatial.max_depth_m=-1", r"spatial\.max_depth_m must be positive, got -1\.0"),
        ("spatial.voxel_size_m=inf", r"spatial\.voxel_size_m must be a finite number, got inf"),
        ("refine.mask_logit=nan", r"refine\.mask_logit must be a finite number, got nan"),
        ("refine.mask_logit=0", r"refine\.mask_logit must be positive, got 0\.0"),
        ("alignment.clusters=0", r"alignment\.clusters must be in 1\.\.255 \(labels are uint8\), got 0"),
    ],
)
def test_non_finite_and_out_of_range_values_name_the_key_and_the_value(setting, message):
    """Before: NaN and inf thresholds and logits were accepted, and range errors gave no value."""
    with pytest.raises(PipelineConfigError, match=rf"^`overrides` {setting}: {message}$"):
        load_preset("spatial", [setting])


def test_non_finite_values_in_a_file_name_the_file(tmp_path):
    path = tmp_path / "nan.toml"
    path.write_text(
        'name = "x"\n[alignment]\ngrid_size = 8\nclusters = 4\npca_components = 4\n'
        "[prompts]\nthreshold = nan\n"
    )
    with pytest.raises(
        PipelineConfigError, match=r"nan\.toml: prompts\.threshold must be a finite number, got nan"
    ):
        load_preset(str(path))


def test_a_preset_that_is_not_utf8_is_a_config_error(tmp_path):
    path = tmp_path / "latin1.toml"
    path.write_bytes('name = "caf\xe9"\n'.encode("latin-1"))
    with pytest.raises(PipelineConfigError, match=r"latin1\.toml: not valid TOML: 'utf-8' codec"):
        load_preset(str(path))


@pytest.mark.parametrize("template", ["{}{}", "{}{", "a {} {name}", "{} }", "{{}}", "{:{}}"])
def test_prompt_templates_that_cannot_be_filled_are_refused(template):
    with pytest.raises(
        PipelineConfigError, match=r"`overrides` prompts\.template=.*: prompts\.template must"
    ):
        load_preset("small", [f"prompts.template={template}"])


def test_prompt_templates_with_escaped_braces_work():
    for template in ("a {} photo", "{{tag}} {}", "{} {{x}}"):
        preset = load_preset("small", [f"prompts.template={template}"])
        assert preset.prompts.template.format("road")  # fills without error


DEEP = 5000  # tomllib ended in RecursionError (an internal error) at a few hundred levels


@pytest.mark.parametrize("depth", [40, DEEP])
def test_values_nested_too_deep_are_one_config_error(tmp_path, depth):
    nested = "[" * depth + "]" * depth
    path = tmp_path / "deep.toml"
    path.write_text(f'name = "x"\n[alignment]\ngrid_size = 8\nclusters = 4\npca_components = 4\nx = {nested}')
    with pytest.raises(PipelineConfigError, match=r"deep\.toml: nested more than 32 levels deep$"):
        load_preset(str(path))
    with pytest.raises(
        PipelineConfigError, match=r"^`overrides` prompts\.positive=\[+.*: nested more than 32"
    ):
        load_preset("small", [f"prompts.positive={nested}"])


def test_a_preset_file_over_the_size_bound_is_refused_before_it_is_parsed(tmp_path):
    path = tmp_path / "big.toml"
    path.write_text('name = "x"\n' + "# padding\n" * 120_000)
    with pytest.raises(PipelineConfigError, match=r"big\.toml: preset file of \d+ bytes; at most 1048576"):
        load_preset(str(path))


@pytest.mark.parametrize(
    ("setting", "message"),
    [
        ("encoders.vision_size_px=14000", r"encoders\.vision_size_px must be a multiple of 14 in 14\.\.1792"),
        ("encoders.vision_size_px=0", r"encoders\.vision_size_px must be a multiple of 14 in 14\.\.1792"),
        (
            "encoders.language_short_side_px=16000",
            r"encoders\.language_short_side_px must be a multiple of 16 in 16\.\.2048",
        ),
        ("runtime.batch_size=1000000", r"runtime\.batch_size must be in 1\.\.256, got 1000000"),
    ],
)
def test_sizes_of_the_models_inputs_have_a_stated_range(setting, message):
    """Before: values needing tens of GB were accepted, and the run was killed by memory."""
    with pytest.raises(PipelineConfigError, match=rf"^`overrides` {setting}: {message}"):
        load_preset("small", [setting])


@pytest.mark.parametrize("template", ["{{}}{:>300000000}", "{:>300000000}", "{!r}", "{:s}", "{0}"])
def test_templates_with_a_format_spec_are_refused_without_formatting(template):
    # {{}}{:>300000000} passed the old check (its escaped braces hold "{}") and made 300 MB prompts
    with pytest.raises(PipelineConfigError, match=r"prompts\.template must hold one plain \{\}"):
        load_preset("small", [f"prompts.template={template}"])


def test_a_template_longer_than_clip_reads_is_refused():
    with pytest.raises(PipelineConfigError, match=r"prompts\.template must be at most 1000 characters"):
        load_preset("small", ["prompts.template=" + "a " * 600 + "{}"])


def test_a_folder_named_like_a_preset_does_not_hide_it(tmp_path, monkeypatch):
    """A folder of logs called "spatial" in the working directory: --preset spatial is the preset;
    a folder that is no preset's name is refused as a folder."""
    from otas_logs.errors import InputNotFoundError

    (tmp_path / "spatial").mkdir()
    (tmp_path / "drives").mkdir()
    monkeypatch.chdir(tmp_path)
    assert load_preset("spatial").name == "spatial"
    with pytest.raises(InputNotFoundError, match=r"drives: a folder, not a preset file"):
        load_preset("drives")

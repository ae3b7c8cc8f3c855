"""`otas-logs eval` end to end: the oracle on the sample bag scores what annotate's masks score."""

from __future__ import annotations

import json

import numpy as np
import pytest

from otas_logs.cli import main
from tests.jobs._mcap import decoded, header_ns

RANDOM_MODELS = ["--weights", "random", "--device", "cpu", "--no-refine"]


def _prompts():
    from otas_logs.sample.scene import SEMANTIC_CLASSES
    from otas_logs.stages.prompting import PALETTE, PromptClass, PromptSet

    every = [c.name for c in SEMANTIC_CLASSES]
    classes = tuple(
        PromptClass(n, (n,), tuple(o for o in every if o != n), 0.5, PALETTE[i])
        for i, n in enumerate(("road", "tree"))
    )
    return PromptSet(classes, multi_class=True)


def test_the_oracle_scores_the_sample_bag_as_its_annotated_masks(sample_bag, cpu, tmp_path):
    from otas_logs.config import load_preset
    from otas_logs.eval.datasets import log_protocol
    from otas_logs.jobs.annotate import AnnotateRequest, annotate
    from otas_logs.jobs.evaluate import evaluate
    from otas_logs.sample.scene import ROAD
    from tests._bagdata import read_bag
    from tests.stages._oracle import oracle_encoders

    bag = read_bag(sample_bag)
    encoders = oracle_encoders(bag, cpu)
    preset = load_preset("small", refine=False)
    run = evaluate(
        log_protocol(sample_bag, _prompts(), "/ground_truth/semantic"),
        preset,
        encoders,
        config="small",
        dataset="sample",
    )
    road = next(m for m in run.metrics if m.name == "road")
    assert run.frames == 12 and road.frames_present == 12
    out = tmp_path / "oracle.mcap"
    annotate(AnnotateRequest(out=out, bag=sample_bag), preset, encoders, _prompts())
    tp = fp = fn = 0
    for *_, msg in decoded(out, ["/otas/labels"]):
        pred = np.frombuffer(msg.data, np.uint8).reshape(msg.height, msg.width) == 1
        gt = bag.semantic[header_ns(msg.header)] == ROAD
        tp, fp, fn = tp + int((pred & gt).sum()), fp + int((pred & ~gt).sum()), fn + int((~pred & gt).sum())
    assert (road.tp, road.fp, road.fn) == (tp, fp, fn)
    assert road.pooled["iou"] == tp / (tp + fp + fn) >= 0.9


def test_the_cli_writes_the_report_and_json(sample_bag, tmp_path, capsys):
    classes = tmp_path / "classes.toml"
    classes.write_text('[[class]]\nname = "road"\nprompts = ["road"]\n')
    report, as_json = tmp_path / "r.md", tmp_path / "r.json"
    args = [
        "eval",
        str(sample_bag),
        "--format",
        "log",
        "--classes",
        str(classes),
        "--weights",
        "random",
        "--device",
        "cpu",
        "--no-refine",
        "--max-frames",
        "3",
        "--report",
        str(report),
        "--json",
        str(as_json),
    ]
    assert main(args) == 0
    text = report.read_text()
    assert "RANDOM WEIGHTS" in text and "| small | road |" in text and "| TP | FP | FN |" in text
    (run,) = json.loads(as_json.read_text())
    assert run["frames"] == 3 and run["classes"][0]["name"] == "road" and run["random_weights"] is True
    capsys.readouterr()
    before = report.read_bytes()
    assert main(args) == 2  # the overwrite rule, before any model loads
    assert capsys.readouterr().err == f"error: {report}: output exists (use --overwrite to replace it)\n"
    assert report.read_bytes() == before
    assert main([*args[:-5], "1", *args[-4:], "--overwrite"]) == 0
    assert json.loads(as_json.read_text())[0]["frames"] == 1
    names = ["classes.toml", "r.json", "r.md", "r.sweep.csv", "r.sweep.png"]
    assert sorted(p.name for p in tmp_path.iterdir()) == names


def test_without_classes_every_class_of_the_log_is_scored(sample_bag, sample_ros1_bag, tmp_path, capsys):
    from otas_logs.sample.scene import SEMANTIC_CLASSES

    as_json = tmp_path / "all.json"
    base = ["eval", "--format", "log", "--weights", "random", "--device", "cpu", "--no-refine"]
    assert main([*base[:1], str(sample_bag), *base[1:], "--max-frames", "1", "--json", str(as_json)]) == 0
    (run,) = json.loads(as_json.read_text())
    assert [m["name"] for m in run["classes"]] == [c.name for c in SEMANTIC_CLASSES]  # in id order
    assert sum(m["tp"] + m["fn"] for m in run["classes"]) == 160 * 120  # every pixel has a named class
    capsys.readouterr()
    assert main([*base[:1], str(sample_ros1_bag), *base[1:]]) == 1
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("error: ") and "semantic_classes" in err


def test_compare_runs_presets_side_by_side(sample_bag, tmp_path):
    classes = tmp_path / "classes.toml"
    classes.write_text('[[class]]\nname = "road"\nprompts = ["road"]\n')
    as_json = tmp_path / "r.json"
    args = [
        "eval",
        str(sample_bag),
        "--format",
        "log",
        "--classes",
        str(classes),
        "--weights",
        "random",
        "--device",
        "cpu",
        "--no-refine",
        "--max-frames",
        "2",
        "--compare",
        "small,orfd",
        "--json",
        str(as_json),
    ]
    assert main(args) == 0
    runs = json.loads(as_json.read_text())
    assert [r["config"] for r in runs] == ["small", "orfd"] and all(r["frames_per_s"] > 0 for r in runs)


def test_3d_scores_the_oracle_map_against_ground_truth_voxels(sample_bag, cpu, tmp_path):
    from otas_logs.config import load_preset
    from otas_logs.jobs.evaluate import evaluate_map
    from tests._bagdata import read_bag
    from tests.stages._oracle import oracle_encoders

    encoders = oracle_encoders(read_bag(sample_bag), cpu, grid=64)  # as fine as the map (see test_map)
    run = evaluate_map(
        sample_bag, load_preset("spatial"), encoders, _prompts(), gt_topic="/ground_truth/semantic"
    )
    assert run.frames == 12 and run.protocol == "log-3d"
    for m in run.metrics:
        print(f"3D eval IoU {m.name}: {m.pooled['iou']:.3f} (TP {m.tp}, FP {m.fp}, FN {m.fn})")
        assert m.pooled["iou"] >= 0.8, (m.name, m.pooled)
        assert m.tp + m.fn > 100  # voxels, not a handful


def test_3d_on_the_cli_and_its_usage_errors(sample_bag, tmp_path, capsys):
    classes = tmp_path / "classes.toml"
    classes.write_text('[[class]]\nname = "road"\nprompts = ["road"]\n')
    report = tmp_path / "r.md"
    base = ["eval", str(sample_bag), "--classes", str(classes), "--weights", "random", "--device", "cpu"]
    assert (
        main(
            [
                *base,
                "--format",
                "log",
                "--3d",
                "--max-frames",
                "4",
                "--set",
                "alignment.grid_size=16",
                "--report",
                str(report),
            ]
        )
        == 0
    )
    assert "| spatial (3D) | road |" in report.read_text() and "voxels of the whole map" in report.read_text()
    capsys.readouterr()
    assert (
        main([*base, "--format", "orfd", "--3d"]) == 2
        and "--3d needs --format log" in capsys.readouterr().err
    )


def test_the_paper_protocols_default_to_their_presets(tmp_path):
    """eval --format rellis runs the rellis preset on the 1024 x 1024 input (its CLIP at 1024 px,
    64 x 64 cells, is tested in tests/stages/test_architectures.py; here at 224 px, 6x faster)."""
    import cv2

    seq = tmp_path / "rellis" / "00000"
    (seq / "pylon_camera_node").mkdir(parents=True)
    (seq / "pylon_camera_node_label_id").mkdir()
    rgb = np.random.default_rng(0).integers(0, 256, size=(60, 96, 3), dtype=np.uint8)
    cv2.imwrite(str(seq / "pylon_camera_node" / "f.jpg"), rgb)
    cv2.imwrite(str(seq / "pylon_camera_node_label_id" / "f.png"), np.ones((60, 96), np.uint8))
    as_json = tmp_path / "r.json"
    args = ["eval", str(tmp_path / "rellis"), "--format", "rellis", "--weights", "random", "--device", "cpu"]
    args += ["--set", "encoders.language_short_side_px=224"]
    assert main([*args, "--json", str(as_json)]) == 0
    (run,) = json.loads(as_json.read_text())
    assert run["config"] == "rellis" and run["frames"] == 1
    dirt = next(m for m in run["classes"] if m["name"] == "dirt")
    assert dirt["tp"] + dirt["fn"] == 1024 * 1024  # every pixel is dirt, scored at 1024 x 1024


def test_the_sweep_reuses_the_similarity_and_scores_the_report_at_the_preset_threshold(sample_bag, cpu):
    from otas_logs.config import load_preset
    from otas_logs.eval.datasets import log_protocol
    from otas_logs.eval.sweep import SWEEP_THRESHOLDS
    from otas_logs.jobs.evaluate import evaluate
    from tests._bagdata import read_bag
    from tests.stages._oracle import oracle_encoders

    encoders = oracle_encoders(read_bag(sample_bag), cpu)
    preset = load_preset("small", refine=False)
    protocol = log_protocol(sample_bag, _prompts(), "/ground_truth/semantic")
    run = evaluate(protocol, preset, encoders, config="small", dataset="sample", max_frames=4, sweep=True)
    sweep = run.sweep
    assert (
        sweep is not None and sweep.thresholds == SWEEP_THRESHOLDS and set(sweep.counts) == {"road", "tree"}
    )
    for m in run.metrics:
        at = sweep.preset_index(m.name)
        assert sweep.thresholds[at] == 0.5 and sweep.counts[m.name][at] == (m.tp, m.fp, m.fn)
        ious = [r["iou"] for r in sweep.metrics(m.name)]
        assert sweep.best(m.name) == int(np.nanargmax(ious))
        assert run.best_thresholds()[m.name] == sweep.thresholds[sweep.best(m.name)]
    road = sweep.counts["road"]
    assert road[0][1] >= road[-1][1] and road[-1][0] == 0  # threshold 1: nothing passes (strictly above)


def _sweep_args(sample_bag, classes, *outputs):
    base = ["eval", str(sample_bag), "--format", "log", "--classes", str(classes), "--weights", "random"]
    return [*base, "--device", "cpu", "--no-refine", "--max-frames", "2", *outputs]


def test_the_cli_writes_the_sweep_beside_the_report(sample_bag, tmp_path, capsys):
    import csv

    import cv2

    from otas_logs.eval.sweep import CSV_COLUMNS, SWEEP_THRESHOLDS

    classes = tmp_path / "classes.toml"
    classes.write_text(
        '[[class]]\nname = "road"\nprompts = ["road"]\nthreshold = 0.55\n'
        '[[class]]\nname = "tree"\nprompts = ["tree"]\nthreshold = 0.55\n'
    )
    report, as_json = tmp_path / "drive.eval.md", tmp_path / "drive.eval.json"
    args = _sweep_args(sample_bag, classes, "--report", str(report), "--json", str(as_json))
    assert main(args) == 0
    table = tmp_path / "drive.eval.sweep.csv"
    with open(table, newline="") as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == CSV_COLUMNS
    thresholds = sorted({*SWEEP_THRESHOLDS, 0.55})
    assert [(r["class"], float(r["threshold"])) for r in rows] == [
        (c, t) for c in ("road", "tree") for t in thresholds
    ]
    (run,) = json.loads(as_json.read_text())
    for m in run["classes"]:
        mine = [r for r in rows if r["class"] == m["name"]]
        (own,) = [r for r in mine if r["preset_threshold"] == "1"]
        assert float(own["threshold"]) == 0.55
        assert (int(own["tp"]), int(own["fp"]), int(own["fn"])) == (m["tp"], m["fp"], m["fn"])
        if own["iou"]:
            assert float(own["iou"]) == pytest.approx(m["pooled"]["iou"], abs=1e-6)
        ious = [float(r["iou"]) if r["iou"] else np.nan for r in mine]
        (best,) = [i for i, r in enumerate(mine) if r["best_iou"] == "1"]
        assert best == int(np.nanargmax(ious))
        assert run["best_thresholds"][m["name"]] == float(mine[best]["threshold"])
    assert "## Threshold sweep" in report.read_text() and "drive.eval.sweep.png" in report.read_text()
    image = cv2.imread(str(tmp_path / "drive.eval.sweep.png"))
    assert image is not None and image.shape[0] >= 300 and image.shape[1] >= 2 * 400
    capsys.readouterr()
    before = table.read_bytes()
    assert main(_sweep_args(sample_bag, classes, "--json", str(tmp_path / "drive.eval.x"))) == 2
    assert capsys.readouterr().err == f"error: {table}: output exists (use --overwrite to replace it)\n"
    assert table.read_bytes() == before
    assert main(_sweep_args(sample_bag, classes, "--json", str(tmp_path / "only.json"))) == 0
    assert (tmp_path / "only.sweep.csv").is_file() and (tmp_path / "only.sweep.png").is_file()
    assert not list(tmp_path.glob(".*partial*"))


def test_every_camera_is_scored_on_its_own_and_together(tmp_path, capsys):
    """The sample with two cameras: /camera's ground truth is outside its namespace (paired by
    name), /camera_left's under it (paired by namespace)."""
    from otas_logs.sample import SampleOptions, write_sample_bag

    options = SampleOptions(frames=3, width=64, height=48, cameras=2)
    log = write_sample_bag(tmp_path / "rig.mcap", options).path
    classes = tmp_path / "classes.toml"
    classes.write_text('[[class]]\nname = "road"\nprompts = ["road"]\n')
    alone = ["eval", str(log), "--format", "log", "--classes", str(classes), *RANDOM_MODELS]
    base = [*alone, "--camera", "all"]
    left = ["--gt-topic", "/camera_left/ground_truth/semantic"]
    report, as_json = tmp_path / "r.md", tmp_path / "r.json"
    both = [
        "--gt-topic",
        "/camera=/ground_truth/semantic",
        *left,
        "--report",
        str(report),
        "--json",
        str(as_json),
    ]
    assert main([*base, *both]) == 0
    (run,) = json.loads(as_json.read_text())
    cameras = {c["camera"]: c for c in run["cameras"]}
    assert [(c, v["frames"]) for c, v in cameras.items()] == [("/camera", 3), ("/camera_left", 3)]
    assert run["frames"] == 6
    for count in ("tp", "fp", "fn"):  # the overall row pools both cameras' pixels
        road = [next(m for m in c["classes"] if m["name"] == "road") for c in cameras.values()]
        overall = next(m for m in run["classes"] if m["name"] == "road")[count]
        assert overall == sum(m[count] for m in road)
    assert (
        "## By camera" in report.read_text() and "| small | /camera_left | 3 | road |" in report.read_text()
    )
    capsys.readouterr()
    # a camera with no ground-truth topic is said, and its frames are not scored
    one = tmp_path / "one.json"
    assert main([*base, *left, "--json", str(one)]) == 0
    assert "warning: camera /camera has no --gt-topic: its frames are not scored" in capsys.readouterr().err
    (only,) = json.loads(one.read_text())
    assert only["frames"] == 3 and [c["camera"] for c in only["cameras"]] == ["/camera_left"]
    # a topic under no camera, or named for a camera the log has not: one line before any model loads
    assert main([*base, "--gt-topic", "/ground_truth/semantic", *left]) == 2
    err = capsys.readouterr().err
    assert "ground-truth topic '/ground_truth/semantic' is under no camera's namespace" in err
    assert (
        "pair it with its camera as --gt-topic CAMERA=/ground_truth/semantic" in err and "models:" not in err
    )
    assert main([*base, "--gt-topic", "/front=/ground_truth/semantic", *left]) == 2
    err = capsys.readouterr().err
    assert "--gt-topic /front=/ground_truth/semantic: '/front' is not a camera of the log" in err
    # one camera named, the default ground truth: another camera's labels are said to be so
    assert main([*alone, "--camera", "/camera_left", "--max-frames", "1"]) == 0
    said = capsys.readouterr().err
    assert "warning: ground truth /ground_truth/semantic is in frame camera_color_optical_frame" in said
    assert main([*alone, "--camera", "/camera_left", "--max-frames", "1", *left]) == 0
    assert "are they its labels" not in capsys.readouterr().err
    assert main([*alone, "--3d", "--gt-topic", "/camera=/ground_truth/semantic"]) == 2
    assert "--3d scores one map against one --gt-topic TOPIC" in capsys.readouterr().err

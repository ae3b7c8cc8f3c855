"""`otas-logs eval` end to end: the oracle on the sample bag scores what annotate's masks score."""

from __future__ import annotations

import json

import numpy as np

from otas_logs.cli import main
from tests.jobs._mcap import decoded, header_ns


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
    assert sorted(p.name for p in tmp_path.iterdir()) == ["classes.toml", "r.json", "r.md"]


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
    """eval --format rellis runs the rellis preset (CLIP at 64 x 64 on the 1024 x 1024 input)."""
    import cv2

    seq = tmp_path / "rellis" / "00000"
    (seq / "pylon_camera_node").mkdir(parents=True)
    (seq / "pylon_camera_node_label_id").mkdir()
    rgb = np.random.default_rng(0).integers(0, 256, size=(60, 96, 3), dtype=np.uint8)
    cv2.imwrite(str(seq / "pylon_camera_node" / "f.jpg"), rgb)
    cv2.imwrite(str(seq / "pylon_camera_node_label_id" / "f.png"), np.ones((60, 96), np.uint8))
    as_json = tmp_path / "r.json"
    args = ["eval", str(tmp_path / "rellis"), "--format", "rellis", "--weights", "random", "--device", "cpu"]
    assert main([*args, "--json", str(as_json)]) == 0
    (run,) = json.loads(as_json.read_text())
    assert run["config"] == "rellis" and run["frames"] == 1
    dirt = next(m for m in run["classes"] if m["name"] == "dirt")
    assert dirt["tp"] + dirt["fn"] == 1024 * 1024  # every pixel is dirt, scored at 1024 x 1024

"""SAM 2.1 refinement: our batched mask-prompt decoding equals SAM2ImagePredictor's own, per prompt."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from otas_logs.stages.refine import prompt_logits


def test_refine_matches_the_sam2_predictor_best_of_three(sam_tiny):
    from sam2.sam2_image_predictor import SAM2ImagePredictor

    torch.manual_seed(5)
    images = torch.rand(2, 3, 96, 128)
    embedding = sam_tiny.embed(images)
    scores = torch.rand(3, 16, 16)  # continuous d x d maps, as the paper prompts
    logits = prompt_logits(scores, sam_tiny.prompt_size, "continuous")
    assert sam_tiny.prompt_size == 256 and logits.shape == (3, 256, 256)
    predictor = SAM2ImagePredictor(sam_tiny.model)
    predictor._features = {"image_embed": embedding.image_embed, "high_res_feats": list(embedding.high_res)}
    predictor._orig_hw = [(96, 128)] * 2
    predictor._is_image_set = predictor._is_batch = True
    for frame in range(2):
        ours = sam_tiny.refine(embedding, frame, logits)
        for m in range(3):
            with torch.inference_mode():
                theirs, iou, _ = predictor._predict(
                    None, None, mask_input=logits[m : m + 1, None], multimask_output=True, img_idx=frame
                )
            best = theirs[0, int(iou[0].argmax())]
            np.testing.assert_array_equal(ours[m].numpy(), best.numpy())


def test_the_embedding_uses_sams_own_image_transform(sam_tiny):
    """SAM2ImagePredictor.set_image: ToTensor, Resize((1024, 1024)) on the float tensor, ImageNet."""
    from sam2.utils.transforms import SAM2Transforms

    rng = np.random.default_rng(1)
    rgb = rng.integers(0, 256, size=(96, 128, 3), dtype=np.uint8)
    theirs = SAM2Transforms(1024, 0.0)(rgb)[None]
    with torch.inference_mode():
        expected = sam_tiny.model.forward_image(theirs)["vision_features"]
    images = torch.from_numpy(rgb).permute(2, 0, 1)[None].float() / 255
    ours = sam_tiny.embed(images).image_embed
    if sam_tiny.model.directly_add_no_mem_embed:
        expected = expected + sam_tiny.model.no_mem_embed.reshape(1, -1, 1, 1)
    torch.testing.assert_close(ours, expected, atol=1e-5, rtol=1e-5)


def test_refine_takes_no_prompts_and_checks_shapes(sam_tiny):
    from otas_logs.errors import ShapeError

    images = torch.rand(1, 3, 64, 80)
    embedding = sam_tiny.embed(images)
    assert sam_tiny.refine(embedding, 0, torch.zeros(0, 256, 256)).shape == (0, 64, 80)
    with pytest.raises(ShapeError):
        sam_tiny.refine(embedding, 0, torch.zeros(1, 32, 32))


def test_image_features_are_forward_images_bit_for_bit(sam_tiny, monkeypatch):
    """The features without the neck's positional encodings equal sam2's own forward_image, and a
    neck this rule does not know (average fusion) goes through forward_image itself."""
    from otas_logs.models.sam2_refiner import image_features

    torch.manual_seed(7)
    x = torch.randn(1, 3, 512, 512)  # Hiera and the neck take any size; a quarter of 1024's work
    model = sam_tiny.model
    with torch.inference_mode():
        theirs = model.forward_image(x)["backbone_fpn"]
        ours = image_features(model, x)
        assert len(ours) == len(theirs) == 3
        for mine, expected in zip(ours, theirs, strict=True):
            assert mine.shape == expected.shape and torch.equal(mine, expected)
        monkeypatch.setattr(model.image_encoder.neck, "fuse_type", "avg")
        averaged = model.forward_image(x)["backbone_fpn"]
        assert not torch.equal(averaged[-1], theirs[-1])  # level 2 takes the top-down path
        for mine, expected in zip(image_features(model, x), averaged, strict=True):
            assert torch.equal(mine, expected)

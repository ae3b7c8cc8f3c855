"""SAM 2.1 refinement: our batched mask-prompt decoding equals SAM2ImagePredictor's own, per mask."""

from __future__ import annotations

import numpy as np
import torch


def _prompt_logits(masks, size, logit):
    prompt = torch.nn.functional.interpolate(masks[:, None].float(), size=(size, size), mode="bilinear")
    return torch.where(prompt > 0.5, logit, -logit)


def test_refine_matches_the_sam2_predictor_best_of_three(sam_tiny):
    from sam2.sam2_image_predictor import SAM2ImagePredictor

    torch.manual_seed(5)
    images = torch.rand(2, 3, 96, 128)
    embedding = sam_tiny.embed(images)
    masks = torch.zeros(2, 96, 128, dtype=torch.bool)
    masks[0, 50:] = True
    masks[1, :, :40] = True
    predictor = SAM2ImagePredictor(sam_tiny.model)
    predictor._features = {"image_embed": embedding.image_embed, "high_res_feats": list(embedding.high_res)}
    predictor._orig_hw = [(96, 128)] * 2
    predictor._is_image_set = predictor._is_batch = True
    for frame in range(2):
        ours = sam_tiny.refine(embedding, frame, masks)
        for m in range(2):
            logits = _prompt_logits(masks[m : m + 1], sam_tiny.mask_size, sam_tiny.mask_logit)
            with torch.inference_mode():
                theirs, iou, _ = predictor._predict(
                    None, None, mask_input=logits, multimask_output=True, img_idx=frame
                )
            best = theirs[0, int(iou[0].argmax())]
            np.testing.assert_array_equal(ours[m].numpy(), best.numpy())


def test_refine_keeps_empty_masks_empty_and_checks_shapes(sam_tiny):
    import pytest

    from otas_logs.errors import ShapeError

    images = torch.rand(1, 3, 64, 80)
    embedding = sam_tiny.embed(images)
    empty = torch.zeros(2, 64, 80, dtype=torch.bool)
    assert not sam_tiny.refine(embedding, 0, empty).any()
    with pytest.raises(ShapeError):
        sam_tiny.refine(embedding, 0, torch.zeros(1, 32, 32, dtype=torch.bool))

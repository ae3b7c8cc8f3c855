"""Encoders (DINOv2, MaskCLIP dense CLIP, CLIP text), the SAM 2.1 refiner, and where weights come from.

Nothing heavy is imported here: timm, open_clip and sam2 load when a model is built.
"""

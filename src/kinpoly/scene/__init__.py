"""Scene objects (chair, push box, step box, obstacle) with the original release's sizes and masses."""

from kinpoly.scene.objects import (
    OBJECT_CLASSES,
    OBJECT_SIZES,
    chair,
    make_object,
    obstacle,
    push_box,
    step_box,
)

__all__ = ["OBJECT_CLASSES", "OBJECT_SIZES", "chair", "make_object", "obstacle", "push_box", "step_box"]

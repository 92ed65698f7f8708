"""Egocentric interaction sequences built from real retargeted motion (sit from real SAMP captures;
push, step and avoid synthesized from real locomotion; loco as captured)."""

from kinpoly.synth.common import SynthSkip, make_sequence, max_joint_accel, physics_checks

__all__ = ["SynthSkip", "make_sequence", "max_joint_accel", "physics_checks"]

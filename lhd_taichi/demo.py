"""`lhd demo`: the project's main job.

At this stage of the project the demo is the soil demo (settle a default pile, push a
bucket-shaped tool into it, report mass and forces, write a point-cloud image); the coupled
loading demo replaces it once the environments exist.
"""
from __future__ import annotations


def main(argv: list[str]) -> int | None:
    from soil_mpm.demo import main as soil_demo
    return soil_demo(argv)

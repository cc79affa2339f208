"""Drone-to-drone data: camera model, HDF5 schema and loader, ground-truth maps, synthetic renderer.

    from d2d_drone.data import Camera, D2DDataset, load_dataset, save_dataset, gt_maps, render_frames, SCHEMA
"""
from d2d_drone.data.camera import Camera
from d2d_drone.data.gtmaps import disc_cell_coverage, gt_maps
from d2d_drone.data.render import render_frames
from d2d_drone.data.schema import SCHEMA, SPLIT_NAMES, D2DDataset, assign_split, load_dataset, save_dataset

__all__ = ["Camera", "D2DDataset", "SCHEMA", "SPLIT_NAMES", "assign_split", "disc_cell_coverage", "gt_maps",
           "load_dataset", "render_frames", "save_dataset"]

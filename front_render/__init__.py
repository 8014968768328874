"""front-render: 3D-FRONT houses -> the Panoptic 3D 3D-FRONT dataset, rendered with Blender Cycles."""

__version__ = "0.1.0"

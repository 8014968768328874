"""The generator of small houses in the 3D-FRONT format, so that everything runs without the real data."""

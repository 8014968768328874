"""Reading the inputs: 3D-FRONT houses, 3D-FUTURE models, official cameras, textures."""

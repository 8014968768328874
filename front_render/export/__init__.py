"""`front-render export --format`: the consumers' file formats (Mesh R-CNN, COCOA, WebDataset, PAN3D, InstPIFu, GLB)."""

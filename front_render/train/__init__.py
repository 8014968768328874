"""Training on a build: detectron2 registrations, the Mesh R-CNN adapter, the seed's table."""

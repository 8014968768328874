"""Planning and running the renders: jobs, camera sampling, lighting, the Blender workers and their executors, resume, the run report."""

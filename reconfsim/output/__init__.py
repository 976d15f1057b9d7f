"""What a run writes and shows: result folders (complete or absent), output paths, the
summaries' shared parts, figure drawing and the meshcat replay."""

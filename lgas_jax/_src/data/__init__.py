"""Training samples: generation and sharded datasets."""

"""End-to-end pipelines that compose the parts: the demo and the paper's experiment protocol."""

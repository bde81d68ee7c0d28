"""Loop closure: Sim(3) algebra and pose-graph optimisation (paper Sec. III-C)."""

"""donuts_mj: the physical DONUT model in MuJoCo, its primitives, the executor and the CLI."""

"""Command-line tools over the core (design, simulate, ...); each has ``main(argv)``."""

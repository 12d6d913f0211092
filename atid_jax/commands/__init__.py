"""CLI subcommands, one module each (see `atid_jax.cli`)."""

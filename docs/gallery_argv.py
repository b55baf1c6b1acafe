"""The command line the documentation site runs every example with (sphinx-gallery's
``reset_argv``, named by module so that the configuration stays picklable)."""


def example_argv(gallery_conf: dict, script_vars: dict) -> list[str]:
    """Tiny sizes: each example's table in a few seconds."""
    return ["--sims", "4", "--steps", "200"]

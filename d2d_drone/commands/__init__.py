"""The task's CLI commands (registered in pyproject.toml under d2d_deploy.commands)."""

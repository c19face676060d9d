"""Example plugins installed through entry points (see pyproject.toml); nothing is imported here,
so `cloth-sandbox plugins` loads each module only when it is listed or used."""

"""Built-in constraint plugins of cloth-sandbox (registered like user plugins)."""

"""Private implementation of mjx_label; the public surface is `mjx_label/__init__.py`."""

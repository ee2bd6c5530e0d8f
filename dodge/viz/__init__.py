"""Pictures of motions, regions and numbers (headless; functions return figures or HTML)."""
from .html import animation_html, write_animation  # noqa: F401

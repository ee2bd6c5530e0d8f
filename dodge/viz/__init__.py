"""Pictures of motions, regions and numbers (headless; functions return figures or HTML).

Every plotting function returns a :class:`matplotlib.figure.Figure` on an
Agg canvas (nothing opens a window; Jupyter shows it inline), and the
numbers behind a picture are available without matplotlib
(:func:`funnel_counts`, :func:`coverage_table`, :func:`candidate_masks`,
:func:`grid_cell_counts`).  The animation is self-contained HTML that plays
offline (:func:`write_animation`, :func:`notebook_animation`).
"""
from .coverage import attack_geometry, character_frame, coverage_heatmap, coverage_table
from .figures import (FUNNEL_STAGES, annotation_timeline, funnel_counts, project_view,
                      stage_funnel, stick_figures)
from .html import animation_html, caption_for, joint_sides, notebook_animation, write_animation
from .regions import (CandidateMasks, candidate_masks, dodge_masks, grid_cell_counts,
                      grid_cells_figure, grid_touched_cells, slab_mask_figure)

__all__ = ["FUNNEL_STAGES", "CandidateMasks", "animation_html", "annotation_timeline",
           "attack_geometry", "candidate_masks", "caption_for", "character_frame",
           "coverage_heatmap", "coverage_table", "dodge_masks", "funnel_counts",
           "grid_cell_counts", "grid_cells_figure", "grid_touched_cells", "joint_sides",
           "notebook_animation", "project_view",
           "slab_mask_figure", "stage_funnel", "stick_figures", "write_animation"]

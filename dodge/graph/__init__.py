"""Motion graph: frame distance, transitions, edges (DESIGN.md §4 "Motion graph")."""

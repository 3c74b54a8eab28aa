"""Static figures (matplotlib, headless Agg, no pyplot state): the paper's uncertainty heatmaps.

`plot_field` draws one field (Figure 2: a heatmap with the scenario and flown tracks on it);
`plot_field_grid` a grid of fields on one colour scale (Figure 3: fields at several training steps);
`plot_divergence` a compare report's divergence between backends against decisions. PNGs are written
atomically.
"""

from flightuq.figures.divergence import divergence_figure, plot_divergence
from flightuq.figures.heatmap import field_figure, field_grid_figure, plot_field, plot_field_grid, save_png

__all__ = [
    "divergence_figure",
    "field_figure",
    "field_grid_figure",
    "plot_divergence",
    "plot_field",
    "plot_field_grid",
    "save_png",
]

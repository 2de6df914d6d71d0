"""Figures and renderings: learning curves from run directories, the Table 1 chart, and
predator-prey frames / GIFs. matplotlib and Pillow are imported only when used."""

from zacl.viz.plots import plot_runs, plot_table1, read_metrics
from zacl.viz.render import render_predator_prey, rollout_states, save_gif, save_mp4

__all__ = ["plot_runs", "plot_table1", "read_metrics", "render_predator_prey", "rollout_states",
           "save_gif", "save_mp4"]

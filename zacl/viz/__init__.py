"""Figures and renderings: learning curves from run directories, the Table 1 chart, and
predator-prey frames / GIFs. matplotlib and Pillow are imported only when used."""

from zacl.viz.plots import plot_runs, plot_table1, read_metrics

__all__ = ["plot_runs", "plot_table1", "read_metrics"]

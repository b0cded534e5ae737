"""Charts: GIS files (GeoJSON, GeoPackage, Shapefile, QGroundControl `.plan` geofences) and
picture charts, as the grid the boat plans on (`load_chart`), with `usvd chart check / show`."""

from usvd.charts.chart import SITL_HOME, Chart
from usvd.charts.load import load_chart
from usvd.charts.shapes import is_gis

__all__ = ["SITL_HOME", "Chart", "is_gis", "load_chart"]

"""MJCF templates and parameter profiles of the DONUT module (installed as ``donuts_mj.models``)."""

"""Topological navigation (pure): maps of polytunnels on networkx, map files (our YAML and LCAS
tmap2 import), validation, routes and harvest tours. See docs/maps.md."""

from harvestbot.navigation.layouts import (
    image_offsets_m,
    image_spacing_m,
    paper_tunnel,
    synthetic_farm,
)
from harvestbot.navigation.mapfile import dump_map, load_map, parse_map, save_map
from harvestbot.navigation.model import Edge, EdgeAction, Node, NodeKind, Row, TopoMap
from harvestbot.navigation.restrictions import Restriction, parse_restriction
from harvestbot.navigation.routing import Leg, Route, admissible_graph, route
from harvestbot.navigation.tour import ImageStop, Tour, TourSegment, harvest_tour
from harvestbot.navigation.validate import (
    map_problems,
    reachability_warnings,
    robot_types_named,
    validate_map,
)

__all__ = [
    "Edge",
    "EdgeAction",
    "ImageStop",
    "Leg",
    "Node",
    "NodeKind",
    "Restriction",
    "Route",
    "Row",
    "TopoMap",
    "Tour",
    "TourSegment",
    "admissible_graph",
    "dump_map",
    "harvest_tour",
    "image_offsets_m",
    "image_spacing_m",
    "load_map",
    "map_problems",
    "paper_tunnel",
    "parse_map",
    "parse_restriction",
    "reachability_warnings",
    "robot_types_named",
    "route",
    "save_map",
    "synthetic_farm",
    "validate_map",
]

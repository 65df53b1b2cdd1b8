#!/usr/bin/env python3
"""Writes demo_building.osm: the built-in building of `wifiloc demo`.

Two levels of one office wing: a 40 m x 4 m corridor with four 10 m x 8 m rooms on each side,
each room entered through a 1.2 m door (an osmAG passage whose two nodes are shared by the room
and the corridor outlines), a building outline per level, and four APs per level (5 GHz and
2.4 GHz radios, BSSIDs differing only in the last hex digit like real enterprise boxes).
Run it again after changing the layout; the output is deterministic.
"""
import math

LAT0, LON0 = 48.137154, 11.576124  # an arbitrary origin; the map frame is derived from areas
M_PER_DEG_LAT = 111_320.0
M_PER_DEG_LON = 111_320.0 * math.cos(math.radians(LAT0))

nodes = []  # (id, lat, lon, tags)
ways = []   # (id, [node ids], tags)
next_node = [-1000]
next_way = [-5000]
cache = {}


def node(x, y, tags=None, shared=True):
    key = (round(x, 3), round(y, 3))
    if shared and tags is None and key in cache:
        return cache[key]
    next_node[0] -= 1
    nid = next_node[0]
    nodes.append((nid, LAT0 + y / M_PER_DEG_LAT, LON0 + x / M_PER_DEG_LON, tags or []))
    if shared and tags is None:
        cache[key] = nid
    return nid


def way(refs, tags):
    next_way[0] -= 1
    ways.append((next_way[0], refs, tags))


ROOM_W, ROOM_D, COR_W, N = 10.0, 8.0, 4.0, 4
LENGTH = ROOM_W * N
DOOR_AT, DOOR_W = 4.0, 1.2

for level in (1, 2):
    cache.clear()  # each level has its own nodes
    pre = f"L{level}"
    building = f"{pre}-Wing"
    outline = [(0, -ROOM_D), (LENGTH, -ROOM_D), (LENGTH, COR_W + ROOM_D), (0, COR_W + ROOM_D)]
    refs = [node(x, y) for x, y in outline]
    way(refs + [refs[0]], [("indoor", "level"), ("level", str(level)), ("name", building),
                           ("osmAG:areaType", "structure"), ("osmAG:type", "area")])
    # corridor outline: every room corner and door node on both long sides
    south, north = [], []
    for i in range(N):
        x0 = i * ROOM_W
        south += [(x0, 0), (x0 + DOOR_AT, 0), (x0 + DOOR_AT + DOOR_W, 0)]
        north += [(x0, COR_W), (x0 + DOOR_AT, COR_W), (x0 + DOOR_AT + DOOR_W, COR_W)]
    south.append((LENGTH, 0))
    north.append((LENGTH, COR_W))
    ring = south + list(reversed(north))
    refs = [node(x, y) for x, y in ring]
    cor = f"{pre}-COR"
    way(refs + [refs[0]], [("height", "3.2"), ("indoor", "corridor"), ("level", str(level)),
                           ("name", cor), ("osmAG:areaType", "room"),
                           ("osmAG:parent", building), ("osmAG:type", "area")])
    k = 0
    for side, (y0, y1, ydoor) in (("S", (-ROOM_D, 0, 0)), ("N", (COR_W, COR_W + ROOM_D, COR_W))):
        for i in range(N):
            k += 1
            x0 = i * ROOM_W
            name = f"{pre}-{side}{i + 1:02d}"
            if side == "S":
                ring = [(x0, y0), (x0 + ROOM_W, y0), (x0 + ROOM_W, y1),
                        (x0 + DOOR_AT + DOOR_W, y1), (x0 + DOOR_AT, y1), (x0, y1)]
            else:
                ring = [(x0, y0), (x0 + DOOR_AT, y0), (x0 + DOOR_AT + DOOR_W, y0),
                        (x0 + ROOM_W, y0), (x0 + ROOM_W, y1), (x0, y1)]
            refs = [node(x, y) for x, y in ring]
            way(refs + [refs[0]], [("height", "3.2"), ("indoor", "room"), ("level", str(level)),
                                   ("name", name), ("osmAG:areaType", "room"),
                                   ("osmAG:parent", building), ("osmAG:type", "area")])
            a, b = node(x0 + DOOR_AT, ydoor), node(x0 + DOOR_AT + DOOR_W, ydoor)
            way([a, b], [("level", str(level)), ("name", f"{name}-door"),
                         ("osmAG:from", name), ("osmAG:to", cor), ("osmAG:type", "passage")])

# Four APs per level, alternating sides so every room hears several through few walls.
AP_POS = {1: [(5, -4), (25, -4), (15, 8), (35, 8)], 2: [(5, 8), (25, 8), (15, -4), (35, -4)]}
for level, spots in AP_POS.items():
    for j, (x, y) in enumerate(spots):
        box = f"02:5a:4c:{level:02x}:{j:02x}"
        tags = [("osmAG:node:type", "AP"), ("osmAG:WiFi:AP:level", str(level)),
                ("osmAG:WiFi:AP:name", f"AP-L{level}-{j + 1}")]
        for kk, last in enumerate(["20", "21", "22"]):
            tags.append((f"osmAG:WiFi:BSSID:5G:{kk}", f"{box}:{last}".upper()))
        for kk, last in enumerate(["00", "01"]):
            tags.append((f"osmAG:WiFi:BSSID:2.4G:{kk}", f"{box}:{last}".upper()))
        node(x, y, tags=tags, shared=False)

out = ["<?xml version='1.0' encoding='UTF-8'?>",
       "<osm version='0.6' generator='wifiloc gen_demo_building.py'>",
       "  <!-- wifiloc demo building: 2 levels, corridor + 8 rooms each, 8 APs -->"]
for nid, lat, lon, tags in nodes:
    if tags:
        out.append(f"  <node id='{nid}' visible='true' lat='{lat:.10f}' lon='{lon:.10f}'>")
        out += [f"    <tag k='{k}' v='{v}' />" for k, v in tags]
        out.append("  </node>")
    else:
        out.append(f"  <node id='{nid}' visible='true' lat='{lat:.10f}' lon='{lon:.10f}' />")
for wid, refs, tags in ways:
    out.append(f"  <way id='{wid}' visible='true'>")
    out += [f"    <nd ref='{r}' />" for r in refs]
    out += [f"    <tag k='{k}' v='{v}' />" for k, v in tags]
    out.append("  </way>")
out.append("</osm>")
open("demo_building.osm", "w").write("\n".join(out) + "\n")

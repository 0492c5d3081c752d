"""The demo homes' catalogues: each furniture key's size ranges, builder and kind; the furniture of each room kind;
each small object's size and builder; which small objects go on / in each receptacle."""
from __future__ import annotations

from typing import Callable

from ltrrie.synth.furniture import (b_bathtub, b_bed, b_bench, b_cabinet, b_chair, b_counter, b_desk, b_fridge,
                                    b_nightstand, b_shelf, b_sofa, b_table, b_toilet, b_tv_stand, b_wardrobe,
                                    mug_handle, neck, t_basket, t_box, t_cyl, t_laptop, t_plant, t_teddy)

# key: (build, (w range), (d range), (h range), kind)
FURNITURE: dict[str, tuple[Callable, tuple, tuple, tuple, str]] = {
    "table": (b_table, (1.0, 1.4), (0.7, 0.9), (0.72, 0.78), "receptacle"),
    "dining table": (b_table, (1.4, 1.9), (0.85, 1.0), (0.73, 0.77), "receptacle"),
    "coffee table": (b_table, (0.9, 1.2), (0.5, 0.65), (0.4, 0.48), "receptacle"),
    "side table": (b_table, (0.45, 0.6), (0.45, 0.6), (0.5, 0.65), "receptacle"),
    "desk": (b_desk, (1.1, 1.5), (0.6, 0.75), (0.72, 0.76), "receptacle"),
    "shelf": (b_shelf, (0.7, 1.1), (0.3, 0.4), (1.1, 1.8), "receptacle"),
    "bookshelf": (b_shelf, (0.8, 1.2), (0.3, 0.38), (1.6, 2.0), "receptacle"),
    "cabinet": (b_cabinet, (0.7, 1.2), (0.4, 0.55), (0.8, 1.0), "receptacle"),
    "lower kitchen cabinet": (b_counter, (0.8, 1.4), (0.55, 0.62), (0.88, 0.92), "receptacle"),
    "kitchen counter": (b_counter, (1.4, 2.4), (0.6, 0.65), (0.9, 0.93), "receptacle"),
    "kitchen island": (b_counter, (1.2, 1.8), (0.8, 1.0), (0.9, 0.93), "receptacle"),
    "bathroom cabinet": (b_cabinet, (0.6, 0.9), (0.4, 0.5), (0.8, 0.88), "receptacle"),
    "dresser": (b_cabinet, (0.9, 1.3), (0.45, 0.55), (0.8, 1.0), "receptacle"),
    "chest of drawers": (b_cabinet, (0.7, 1.0), (0.45, 0.55), (0.9, 1.2), "receptacle"),
    "nightstand": (b_nightstand, (0.42, 0.5), (0.38, 0.45), (0.55, 0.62), "receptacle"),
    "tv stand": (b_tv_stand, (1.2, 1.6), (0.4, 0.45), (0.5, 0.6), "receptacle"),
    "bed": (b_bed, (1.4, 1.8), (2.0, 2.1), (0.5, 0.58), "receptacle"),
    "sofa": (b_sofa, (1.8, 2.3), (0.85, 0.95), (0.42, 0.46), "receptacle"),
    "armchair": (b_sofa, (0.8, 0.95), (0.8, 0.9), (0.42, 0.46), "receptacle"),
    "chair": (b_chair, (0.42, 0.48), (0.42, 0.48), (0.85, 0.95), "receptacle"),
    "bench": (b_bench, (1.0, 1.4), (0.35, 0.42), (0.45, 0.48), "receptacle"),
    "wardrobe": (b_wardrobe, (1.0, 1.6), (0.55, 0.62), (1.9, 2.1), "other"),
    "refrigerator": (b_fridge, (0.6, 0.75), (0.62, 0.7), (1.7, 1.9), "other"),
    "toilet": (b_toilet, (0.4, 0.42), (0.65, 0.7), (0.42, 0.44), "other"),
    "bathtub": (b_bathtub, (1.5, 1.7), (0.7, 0.8), (0.55, 0.6), "other"),
}

# room kind -> furniture (key, "wall" | "centre", probability); earlier entries are placed first
ROOM_FURNITURE = {
    "living room": [("sofa", "wall", 1), ("coffee table", "centre", 1), ("tv stand", "wall", 1),
                    ("bookshelf", "wall", 1), ("armchair", "wall", 0.7), ("side table", "wall", 0.8),
                    ("cabinet", "wall", 0.5), ("shelf", "wall", 0.5)],
    "kitchen": [("kitchen counter", "wall", 1), ("lower kitchen cabinet", "wall", 1), ("refrigerator", "wall", 1),
                ("table", "centre", 0.7), ("shelf", "wall", 0.6), ("lower kitchen cabinet", "wall", 0.5),
                ("chair", "wall", 0.5)],
    "dining room": [("dining table", "centre", 1), ("cabinet", "wall", 1), ("chair", "wall", 1),
                    ("chair", "wall", 0.8), ("shelf", "wall", 0.6), ("side table", "wall", 0.4)],
    "bedroom": [("bed", "wall", 1), ("nightstand", "wall", 1), ("wardrobe", "wall", 0.8), ("nightstand", "wall", 0.6),
                ("dresser", "wall", 0.7), ("desk", "wall", 0.5), ("chair", "wall", 0.4), ("shelf", "wall", 0.5)],
    "bathroom": [("bathroom cabinet", "wall", 1), ("toilet", "wall", 1), ("shelf", "wall", 1), ("bathtub", "wall", 0.6)],
    "office": [("desk", "wall", 1), ("bookshelf", "wall", 1), ("chair", "wall", 0.8), ("shelf", "wall", 0.8),
               ("cabinet", "wall", 0.6), ("side table", "wall", 0.4)],
    "hallway": [("bench", "wall", 0.7), ("chest of drawers", "wall", 0.8), ("shelf", "wall", 0.7),
                ("side table", "wall", 0.4)],
}
LARGE_EXTRA = {  # large homes: more furniture of the same kinds (more objects, more triangles)
    "living room": [("shelf", "wall", 1), ("side table", "wall", 1), ("cabinet", "wall", 1)],
    "kitchen": [("kitchen island", "centre", 1), ("shelf", "wall", 1)],
    "dining room": [("chair", "wall", 1), ("cabinet", "wall", 1)],
    "bedroom": [("shelf", "wall", 1), ("chest of drawers", "wall", 1)],
    "bathroom": [("shelf", "wall", 0.8)],
    "office": [("bookshelf", "wall", 1), ("cabinet", "wall", 1)],
    "hallway": [("cabinet", "wall", 0.7)],
}



TARGETS: dict[str, tuple[tuple, Callable]] = {
    "cup": t_cyl(0.04, 0.1),
    "mug": t_cyl(0.04, 0.1, mug_handle),  # the handle sticks out on +x: bounding box from the extents
    "bottle": t_cyl(0.035, 0.2, neck(0.014, 0.2, 0.08)),
    "vase": t_cyl(0.06, 0.2, neck(0.035, 0.2, 0.06)),
    "bowl": t_cyl(0.08, 0.06),
    "plate": t_cyl(0.11, 0.02),
    "jar": t_cyl(0.05, 0.12, neck(0.052, 0.12, 0.02)),
    "candle": t_cyl(0.03, 0.12),
    "kettle": t_cyl(0.08, 0.18, neck(0.02, 0.18, 0.04)),
    "pot": t_cyl(0.11, 0.12),
    "shampoo": t_cyl(0.03, 0.18),
    "soap": t_box(0.08, 0.05, 0.03),
    "book": t_box(0.16, 0.23, 0.035),
    "box": t_box(0.25, 0.2, 0.16),
    "pillow": t_box(0.5, 0.32, 0.12),
    "cushion": t_box(0.4, 0.4, 0.1),
    "towel": t_box(0.3, 0.2, 0.06),
    "laptop": t_laptop(),
    "basket": t_basket(),
    "plant": t_plant(),
    "clock": t_box(0.2, 0.06, 0.2),
    "teddy bear": t_teddy(),
    "shoe": t_box(0.1, 0.26, 0.09),
    "bag": t_box(0.35, 0.15, 0.28),
    "backpack": t_box(0.3, 0.18, 0.4),
    "tissue box": t_box(0.22, 0.12, 0.1),
    "cutting board": t_box(0.35, 0.25, 0.02, "wood"),
    "toy": t_box(0.12, 0.12, 0.12),
}
STANDING_BOOK = ((0.035, 0.16, 0.23), t_box(0.035, 0.16, 0.23)[1])

# receptacle -> the targets that go on / in it
TABLE_THINGS = ["cup", "mug", "bowl", "plate", "vase", "book", "bottle", "candle", "basket", "plant", "jar", "tissue box"]
STORAGE_THINGS = ["book", "box", "vase", "clock", "basket", "toy", "teddy bear", "jar", "candle"]
KITCHEN_THINGS = ["bottle", "cup", "mug", "bowl", "plate", "jar", "kettle", "pot", "cutting board"]
TARGETS_FOR = {
    "table": TABLE_THINGS, "dining table": TABLE_THINGS, "coffee table": TABLE_THINGS + ["laptop"],
    "side table": ["cup", "vase", "book", "candle", "plant", "clock"], "desk": ["laptop", "book", "cup", "mug", "box", "bottle"],
    "shelf": STORAGE_THINGS + ["shoe"], "bookshelf": ["book", "book", "book", "box", "vase", "clock", "toy"],
    "cabinet": STORAGE_THINGS, "dresser": STORAGE_THINGS, "chest of drawers": STORAGE_THINGS,
    "nightstand": ["book", "cup", "clock", "candle", "tissue box"], "tv stand": ["box", "book", "vase", "basket", "toy"],
    "lower kitchen cabinet": KITCHEN_THINGS, "kitchen counter": KITCHEN_THINGS, "kitchen island": KITCHEN_THINGS,
    "bathroom cabinet": ["towel", "soap", "shampoo", "bottle", "tissue box", "basket"],
    "bed": ["pillow", "pillow", "teddy bear", "book", "towel", "bag"], "sofa": ["pillow", "cushion", "cushion", "bag", "book"],
    "armchair": ["cushion", "pillow", "book"], "chair": ["bag", "backpack", "box"], "bench": ["bag", "backpack", "box", "shoe"],
}
BATHROOM_SHELF = ["towel", "towel", "soap", "shampoo", "bottle", "basket"]

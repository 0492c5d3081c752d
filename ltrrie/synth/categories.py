"""The demo homes' names: each object key's raw category name in HM3D's ``.semantic.txt`` and MP3D's ``.house``
(every name is a raw category of the HM3D / MP3D reference tables), the MP3D category (C) lines, and the MP3D region
label of each room kind."""
from __future__ import annotations

# name key -> (HM3D raw name, MP3D raw name); every name is a raw category of the HM3D / MP3D reference tables
# (hm3dsem_category_mappings.tsv, mp3d_category_mapping.tsv). The HM3D spelling of "lower kitchen cabinet"
# has a comma and a double space on purpose, as real semantic.txt names do.
RAW_NAMES: dict[str, tuple[str, str]] = {
    "lower kitchen cabinet": ("Kitchen  Cabinet, Lower", "kitchen cabinet"),
    "mug": ("mug", "coffee mug"),
}

# MP3D C lines: raw name -> (category_mapping_index, mpcat40_index, mpcat40_name), from mp3d_category_mapping.tsv
MP3D_CATEGORIES: dict[str, tuple[int, int, str]] = {
    "wall": (1, 1, "wall"), "floor": (4, 2, "floor"), "ceiling": (3, 17, "ceiling"),
    "door frame": (39, 4, "door"), "window": (6, 9, "window"), "picture": (5, 6, "picture"),
    "stairs": (78, 16, "stairs"), "railing": (106, 30, "railing"),
    "table": (15, 5, "table"), "dining table": (97, 5, "table"), "coffee table": (47, 5, "table"),
    "side table": (73, 5, "table"), "desk": (42, 5, "table"), "shelf": (23, 31, "shelving"),
    "bookshelf": (88, 31, "shelving"), "cabinet": (13, 7, "cabinet"), "kitchen cabinet": (35, 7, "cabinet"),
    "bathroom cabinet": (209, 7, "cabinet"), "kitchen counter": (83, 26, "counter"),
    "kitchen island": (198, 26, "counter"), "counter": (66, 26, "counter"), "bed": (26, 11, "bed"),
    "sofa": (103, 10, "sofa"), "armchair": (34, 3, "chair"), "chair": (7, 3, "chair"),
    "nightstand": (27, 13, "chest_of_drawers"), "dresser": (77, 13, "chest_of_drawers"),
    "chest of drawers": (213, 13, "chest_of_drawers"), "tv stand": (136, 36, "furniture"),
    "wardrobe": (90, 36, "furniture"), "bench": (49, 34, "seating"), "refrigerator": (87, 37, "appliances"),
    "toilet": (28, 18, "toilet"), "bathtub": (55, 25, "bathtub"),
    "cup": (208, 39, "objects"), "coffee mug": (1139, 39, "objects"), "book": (58, 39, "objects"),
    "bottle": (82, 39, "objects"), "vase": (36, 39, "objects"), "bowl": (128, 39, "objects"),
    "plate": (135, 39, "objects"), "jar": (409, 39, "objects"), "candle": (150, 39, "objects"),
    "kettle": (497, 39, "objects"), "pot": (41, 39, "objects"), "soap": (193, 39, "objects"),
    "shampoo": (360, 39, "objects"), "box": (45, 39, "objects"), "pillow": (10, 8, "cushion"),
    "cushion": (37, 8, "cushion"), "towel": (21, 20, "towel"), "laptop": (248, 39, "objects"),
    "basket": (108, 39, "objects"), "plant": (16, 14, "plant"), "clock": (113, 39, "objects"),
    "teddy bear": (1551, 39, "objects"), "shoe": (538, 39, "objects"), "bag": (247, 39, "objects"),
    "backpack": (419, 39, "objects"), "tissue box": (133, 39, "objects"), "cutting board": (823, 39, "objects"),
    "toy": (329, 39, "objects"),
}

# MP3D region label of each room kind (one character, as in .house R lines)
ROOM_LABELS = {"living room": "l", "kitchen": "k", "bedroom": "b", "bathroom": "a", "dining room": "d",
               "office": "o", "hallway": "h"}


def raw_name(key: str, source: str) -> str:
    hm, mp = RAW_NAMES.get(key, (key, key))
    return hm if source == "hm3d" else mp

"""Generate ltrrie/vocab/data/ from the HM3D-Semantics and Matterport3D reference tables.

    python -m ltrrie.vocab.build REFERENCE_DIR [--out ltrrie/vocab/data] [--check]

Inputs (in REFERENCE_DIR, tables the HM3D-Semantics and Matterport3D releases publish):
``HM3D_CountsOfObjectTypes.csv`` (``name;count``), ``hm3dsem_category_mappings.tsv`` (``raw_category, category,
mpcat40``) and ``mp3d_category_mapping.tsv`` (TAB, CRLF; ``raw_category, category, ..., mpcat40``). The LTRRIE-FC paper does not publish its 121 + 48 class list, only that it was selected from the
HM3D-Semantics classes; the lists below are that selection, made by a person: frequent HM3D categories first,
a target is a graspable everyday thing a robot could carry, a receptacle is furniture (or a large fixture or
appliance) that things are put on or into. Everything else, structural parts and things fixed to walls and
ceilings included, maps to no class.

Each class lists its *members*: cleaned category names (the ``category`` column of either table) and extra
spellings. A raw name maps to the class whose members contain (in this order) the raw name itself or the row's
cleaned category, each tried exactly, without location words, order-insensitively, without spaces and in
singular/plural; names in :data:`NO_CLASS` stop the search with no class. The frequency of a class is the sum of
the HM3D instance counts of the raw names that map to it; its mpcat40 is the most frequent mpcat40 among them.

Outputs: ``targets.tsv`` / ``receptacles.tsv`` (name, frequency, mpcat40, aliases joined by ``|``), most frequent
first; ``aliases.tsv`` (normalised key -> class, empty for a known name of no class; what the loader reads) and
the per-source raw tables ``hm3d_raw.tsv`` / ``mp3d_raw.tsv`` (raw_category, category, mpcat40, class, role, via).
"""
from __future__ import annotations

import argparse
import csv
import sys
from collections import Counter, defaultdict
from pathlib import Path

from ltrrie.vocab.normalize import compact, drop_noise, normalize, number_variants

N_TARGETS = 121
N_RECEPTACLES = 48

# --------------------------------------------------------------------------------------------------------------
# Curation. Class name -> members (cleaned category names and extra spellings). Order does not matter: the files
# are sorted by HM3D frequency.
# --------------------------------------------------------------------------------------------------------------
TARGETS: dict[str, list[str]] = {
    "pillow": ["pillow", "pillows", "stack of pillows", "throw pillow", "decorative pillow", "bed pillow"],
    "box": ["box", "boxes", "cardboard box", "storage box", "product box", "product boxes", "box of something",
            "box with books", "boxes with books", "stack of boxes", "set of boxes", "package", "cardboard", "crate",
            "box of paper", "box with toys", "box with shoes", "box with photos", "box of fruit", "box of food",
            "box with tea", "stack of product boxes", "storage bin", "shoe box", "beer crate", "box pen",
            "screw box", "keyboard box", "magic marker box"],
    "book": ["book", "books", "stack of books", "cook book", "cookbook", "album", "albums", "stack of albums",
             "notebook", "notebooks", "sticker book", "stack of books / papers", "photo album", "planner"],
    "decoration": ["decoration", "decor", "ornament", "kitchen decoration", "trinket", "plant ornament",
                   "decorative vessel", "decorative bottle", "decorative ceramic", "ceramics", "porcelain",
                   "decorative object", "decorative lantern", "lantern", "decorative item"],
    "towel": ["towel", "bathroom towel", "bath towel", "bath towels", "hand towel", "kitchen towel", "washcloth",
              "dishrag", "hand cloth", "stack of towels", "set of towels", "towels", "rag", "basket of towels",
              "tea towel", "dish towel"],
    "bag": ["bag", "bags", "plastic bag", "shopping bag", "trash bag", "clothes bag", "laundry bag", "toiletry bag",
            "big bag", "bag with something", "stack of bags", "pouches", "bag with sheets", "sleeping bag",
            "firewood bag", "paper bag"],
    "handbag": ["handbag", "purse", "shoulder bag", "clutch bag"],
    "backpack": ["backpack", "rucksack", "school bag"],
    "shoe": ["shoe", "shoes", "boots", "sandals", "slippers", "stack of shoes", "sneakers", "shoes on shelf"],
    "plant": ["plant", "decorative plant", "potted plant", "bonsai tree", "plants", "house plant", "houseplant",
              "small plant", "fake plant", "artificial plant"],
    "flower": ["flower", "flowers", "bouquet", "dried flowers", "artificial flowers"],
    "flowerpot": ["flowerpot", "flower pot", "plant pot", "planter"],
    "vase": ["vase", "flower vase", "decorative vase", "urn", "vases"],
    "clothes": ["clothes", "hanging clothes", "stack of clothes", "cloth", "sheets / clothes", "laundry",
                "clothes on shelf", "shirt", "t-shirt", "stack of t-shirts", "dress", "blouse", "clothing", "socks",
                "apron", "stole", "scarf", "pants", "trousers", "sweater", "decorative cloth"],
    "jacket": ["jacket", "coat", "stack of jackets"],
    "bathrobe": ["bathrobe", "robe"],
    "hat": ["hat", "hats", "cap", "baseball cap", "sombrero", "helmet", "bicycle helmet", "bicycle helmets"],
    "toy": ["toy", "toys", "dog toy", "ship toy", "car model", "boat model", "ship model", "puppet", "model", "rocking horse",
            "toy car", "hoverboard"],
    "stuffed animal": ["stuffed animal", "plush toy", "cuddly toy", "teddy bear", "ragdoll", "ragdoll cat",
                       "mascot", "mascots", "stuffed toy"],
    "doll": ["doll", "dolls"],
    "basket": ["basket", "basket of something", "baskets", "basket with books", "blanket basket",
               "newspaper basket", "bread basket", "basket of fruits", "wicker basket", "storage basket"],
    "toilet paper": ["toilet paper", "wall toilet paper", "toilet paper roll", "toilet roll"],
    "cushion": ["cushion", "round cushion", "sofa cushion", "couch cushion", "seat cushion", "cushions"],
    "bottle": ["bottle", "bottles", "wine bottle", "bottles of wine", "bottle of wine", "bottles of water",
               "bottle of water", "water bottle", "alcohol bottles", "wine"],
    "blanket": ["blanket", "blankets", "throw blanket", "stack of blankets", "decorative quilt", "quilt", "duvet",
                "bed comforter", "comforter", "bedding", "bed sheet", "sheets", "bedspread"],
    "hanger": ["hanger", "clothes hanger", "coat hanger", "cloth hanger", "cloth hangers", "set of hangers",
               "hangers"],
    "container": ["container", "containers", "canister", "glass container", "liquid container", "vessel",
                  "gas container", "food container", "plastic container", "spice boxes", "bread box", "breadbox",
                  "bread bin"],
    "candle": ["candle", "candles"],
    "candle holder": ["candle holder", "candlestick", "candelabra", "candle stand", "candlesticks"],
    "plate": ["plate", "plates", "decorative plate", "dish", "dishes", "stack of plates", "dinnerware",
              "decorative dinnerware", "platter", "salver", "plate of food", "steel plate"],
    "speaker": ["speaker", "speakers", "soundbar", "subwoofer", "stereo", "stereo set", "amplifier"],
    "clock": ["clock", "alarm clock", "antique clock", "table clock", "desk clock"],
    "cup": ["cup", "cups", "teacup", "tea cup", "coffee cup", "glass cup"],
    "mug": ["mug", "coffee mug", "mugs"],
    "glass": ["glass", "drinking glass", "wine glass", "bathroom glass", "glasses of water"],
    "bowl": ["bowl", "bowls", "decorative bowl", "fruit bowl", "bowl of fruit", "bowl of fruits", "bowl with sweets",
             "bowl of sweets", "pet bowl", "salad bowl"],
    "cosmetics": ["cosmetics", "cosmetic", "toiletry", "toiletries", "set of cosmetics", "bath cosmetics",
                  "shower cosmetics", "makeup accessories", "lotion", "makeup", "bathroom stuff",
                  "bathroom utensil", "bathroom utensils", "bath utensil", "bathtub utensil", "shower utensil"],
    "jar": ["jar", "jars", "cookie jar"],
    "can": ["can", "cans", "can of paint", "cans of paint", "tin", "spray can", "spray", "paint can"],
    "detergent": ["detergent", "bottle of detergent", "detergent bottle", "washing powder", "powder soap",
                  "laundry detergent", "cleaning liquid", "liquid cleaner", "cleaning fluid", "cleaner bottle",
                  "cleaning spray", "cleaning paste", "washing stuff", "cleaning powders/ liquids", "toilet cleaner",
                  "cleaner", "cleaning clutter", "cleaning product", "dish soap"],
    "paper": ["paper", "papers", "stack of papers", "document", "documents", "notes", "note", "sticky notes",
              "sheet music", "mail", "card", "envelope", "paper storage", "stack of files", "file"],
    "magazine": ["magazine", "magazines", "pile of magazines", "stack of magazines"],
    "newspaper": ["newspaper", "newspapers"],
    "brochure": ["brochure", "brochures", "leaflets", "leaflet", "menu", "flyer"],
    "folder": ["folder", "folders", "binder", "binders", "file binder", "stack of binders", "document holder",
               "file folder"],
    "fan": ["fan", "desk fan", "floor fan", "electric fan", "table fan"],
    "bucket": ["bucket", "buckets", "pail"],
    "tray": ["tray", "food tray", "decorative tray", "stack of trays", "painting tray", "serving tray", "trays"],
    "telephone": ["telephone", "phone", "antique telephone", "conference phone", "cell phone", "mobile phone",
                  "smartphone", "cordless phone"],
    "toilet brush": ["toilet brush", "toilet brush holder", "toilet brush and holder"],
    "kitchen utensil": ["kitchen utensil", "kitchen utensils", "utensil", "utensils", "flatware", "cutlery",
                        "kitchenware", "spatula", "scoop", "rolling pin", "bottle opener", "fork", "spoon", "ladle",
                        "whisk", "knife stand", "knife holder", "salt and pepper", "salt and pepper grinder"],
    "knife": ["knife", "knives", "knife set", "kitchen knife set", "set of knives", "kitchen knife"],
    "keyboard": ["keyboard", "computer keyboard"],
    "tissue box": ["tissue box", "box of tissues", "box of tissue", "tissue", "tissues", "tissue paper", "napkin",
                   "napkins", "handkerchiefs", "tissue box stand"],
    "soap dispenser": ["soap dispenser", "liquid soap", "soap bottle", "bottle of soap", "hand soap",
                       "bottle dispenser", "dispenser"],
    "soap": ["soap", "bar soap", "soap bar"],
    "soap dish": ["soap dish", "soapbox", "soap tray", "soap holder"],
    "paper towel": ["paper towel", "paper towels", "paper towel roll", "kitchen paper", "cleaning paper",
                    "kitchen roll"],
    "shampoo": ["shampoo", "shampoo bottle", "conditioner", "shower gel", "body wash"],
    "printer": ["printer", "receipt printer", "scanner", "copier", "copier machine"],
    "tool": ["tool", "tools", "hammer", "screwdriver", "pliers", "wrench", "saw", "drill", "spirit level",
             "measuring tape", "silicone gun", "trimmer", "shovel", "rake", "pitchfork", "axe", "painting stuff",
             "construction stuff", "glue", "silicone tube", "sewing tools"],
    "tool box": ["tool box", "toolbox", "sewing box", "sewing set", "tool case"],
    "remote control": ["remote control", "tv remote", "remote", "controller", "console pad", "game controller",
                       "remote controller"],
    "laptop": ["laptop", "notebook computer", "laptop computer"],
    "broom": ["broom", "broomstick", "dustpan", "fireplace brush", "fireplace tool set", "fireplace utensil"],
    "mop": ["mop"],
    "vacuum cleaner": ["vacuum cleaner", "vacuum", "roomba", "hoover", "robot vacuum"],
    "kettle": ["kettle", "electric kettle", "water kettle"],
    "teapot": ["teapot", "tea set", "tea pot", "coffee pot"],
    "statue": ["statue", "sculpture", "figure", "figurine", "statue/art", "art/statue", "elephant sculpture", "bust",
               "figurines", "statuette"],
    "trophy": ["trophy", "medal", "medal collection", "trophies", "award"],
    "guitar": ["guitar", "electric guitar", "ukulele", "acoustic guitar", "bass guitar"],
    "toaster": ["toaster", "toaster oven"],
    "fire extinguisher": ["fire extinguisher", "extinguisher"],
    "cutting board": ["cutting board", "chopping board"],
    "jewelry": ["jewelry", "jewelry box", "box with jewelry", "necklace", "jewellery", "pendant"],
    "ball": ["ball", "football", "basketballs", "basketball", "exercise ball", "fitness ball", "tennis ball",
             "soccer ball", "billiard balls", "balls"],
    "radio": ["radio", "music player", "cd player", "audio player", "record player", "gramophone", "dvd player"],
    "brush": ["brush", "brushes", "hair brush", "hairbrush", "cleaner brush", "scrub brush", "paint brush"],
    "food": ["food", "snack", "snacks", "groceries", "cookies", "bread", "cake", "condiment", "spices", "cat food",
             "cat food bag", "vegetables", "fruit", "fruits", "apple", "banana", "orange"],
    "computer mouse": ["computer mouse", "mouse", "mousepad"],
    "umbrella": ["umbrella", "umbrellas"],
    "coffee machine": ["coffee machine", "coffee maker", "espresso machine", "coffeemaker"],
    "camera": ["camera", "digital camera"],
    "dumbbell": ["dumbbell", "dumbbells", "weight", "weights", "barbell", "kettlebell"],
    "board game": ["board game", "board games", "game board", "chess", "game", "puzzle", "cards"],
    "luggage": ["luggage", "suitcase", "briefcase", "suitcases", "travel bag"],
    "scale": ["scale", "bathroom scale", "weighing scale"],
    "globe": ["globe"],
    "dvd": ["dvd", "dvds", "cd", "cds", "stack of cds", "records", "vinyl records", "cassette", "vinyl"],
    "pen": ["pen", "pencil", "pens", "pencils", "magic marker", "crayon", "marker"],
    "keys": ["keys", "key", "car keys"],
    "jug": ["jug", "pitcher", "carafe"],
    "perfume": ["perfume", "perfume bottle", "perfumes"],
    "toothbrush": ["toothbrush", "electric toothbrush", "toothpaste", "toothbrush holder"],
    "place mat": ["place mat", "placemat", "coaster", "doily", "lace doily", "table pad"],
    "iron": ["iron", "clothes iron", "steam iron"],
    "plunger": ["plunger"],
    "table lamp": ["table lamp", "desk lamp", "bedside lamp", "night lamp", "oil lamp", "decorative lamp",
                   "bed light", "bed cabinet lamp", "reading lamp"],
    "picture frame": ["picture frame", "photo frame", "photo stand", "framed photo", "decorative frame"],
    "watch": ["watch", "wristwatch"],
    "glasses": ["glasses", "eyeglasses", "sunglasses", "spectacles"],
    "tablet": ["tablet", "ipad"],
    "headphones": ["headphones", "headset", "earphones"],
    "pot": ["pot", "cooking pot", "stack of pots", "pot lid", "pots", "saucepan"],
    "pan": ["pan", "frying pan", "pans", "skillet"],
    "yoga mat": ["yoga mat", "exercise mat", "exercise mat roll", "gym mat", "training mat"],
    "stationery": ["stationery", "stapler", "hole puncher", "ruler", "desk organizer", "pencil holder", "pen cup",
                   "pencil case", "calculator", "scissors", "tape"],
    "sponge": ["sponge", "cleaning sponge", "sponges"],
    "hair dryer": ["hair dryer", "hairdryer", "blow dryer"],
    "gift": ["gift", "present", "gift box"],
    "extension cord": ["extension cord", "power strip", "extension lead", "power cord", "charger", "console pad charger",
                       "cable", "cables", "audio cable", "audio cables", "electric cord"],
    "flashlight": ["flashlight", "torch"],
    "ashtray": ["ashtray"],
    "tablecloth": ["tablecloth", "table cloth", "table runner"],
    "skateboard": ["skateboard", "skates", "roller skates"],
    "gloves": ["gloves", "kitchen gloves", "glove", "oven mitt"],
    "game console": ["game console", "console", "video game console"],
    "computer": ["computer", "pc tower", "computer tower", "desktop computer"],
    "monitor": ["monitor", "computer monitor", "computer screen"],
    "firewood": ["firewood", "wood", "logs"],
}

RECEPTACLES: dict[str, list[str]] = {
    "cabinet": ["cabinet", "storage cabinet", "cabinet /w clutter", "cabinet clutter", "cabinet with clutter",
                "shelf / cabinet", "lower cabinet", "drawer cabinet", "desk cabinet", "dish cabinet", "bar cabinet",
                "wine cabinet", "book cabinet", "door cabinet", "storage unit", "storage", "file cabinet",
                "filing cabinet", "cabinet /w cluttered art", "locker", "cupboard", "cabinets", "cabinet table",
                "cabinet counter", "storage space", "closet storage area", "cabinet parts",
                "sideboard", "buffet", "hutch", "credenza"],
    "kitchen cabinet": ["kitchen cabinet", "kitchen lower cabinet", "kitchen cabinet lower", "cabinet kitchen",
                        "refrigerator cabinet", "pantry", "kitchen cupboard", "kitchen cabinets",
                        "upper kitchen cabinet", "kitchen upper cabinet"],
    "wall cabinet": ["wall cabinet", "upper cabinet", "hanging cabinet"],
    "bathroom cabinet": ["bathroom cabinet", "bath cabinet", "medicine cabinet", "shower-bath cabinet",
                         "mirror cabinet", "cabinet mirror"],
    "sink cabinet": ["sink cabinet", "wash cabinet", "vanity", "kitchen sink cabinet", "drawer sink table",
                     "sink table", "bathroom vanity", "vanity cabinet"],
    "display cabinet": ["display cabinet", "display case", "glass cabinet", "china cabinet", "curio cabinet",
                        "showcase", "vitrine"],
    "drawer": ["drawer", "drawers", "cabinet drawer", "kitchen cabinet drawer", "chest drawer",
               "bedside cabinet drawer", "bathroom cabinet drawer"],
    "chair": ["chair", "kitchen chair", "folding chair", "folded chair", "patio chair", "garden chair",
              "stacked chair", "round chair", "soft chair", "camping chair", "rocking chair", "highchair",
              "baby chair", "chair /w clutter", "deck chair", "stack of chairs", "bean bag chair", "beanbag chair",
              "beanbag", "chairs", "plastic chair", "wooden chair", "child chair", "kitchen seating"],
    "dining chair": ["dining chair", "dinner chair", "dining room chair", "dining chairs"],
    "office chair": ["office chair", "desk chair", "computer chair", "swivel chair"],
    "armchair": ["armchair", "sofa chair", "easy chair", "recliner", "double armchair", "spa armchair",
                 "lounge chair", "set of armchairs", "ball chair", "club chair", "reclining chair", "arm chair"],
    "stool": ["stool", "stools", "step stool", "piano stool", "bar chair", "bar stool", "counter stool",
              "kitchen stool"],
    "ottoman": ["ottoman", "pouffe", "pouf", "footstool", "footrest", "foot stand", "leg rest", "ball pouffe",
                "hassock", "foot rest"],
    "sofa": ["sofa", "couch", "l-shaped sofa", "sofa set", "circular sofa", "sectional sofa", "loveseat",
             "love seat", "sofa seat", "coach", "sofa bed", "settee", "chaise longue", "chaise"],
    "bench": ["bench", "sitting bench", "garden bench", "stone bench", "piano bench", "shower bench", "spa bench",
              "chest bench", "pew", "window seat", "weight bench", "sauna seat", "shower seat"],
    "table": ["table", "kitchen table", "folded table", "table stand", "exhibition table", "display table",
              "round table", "tables", "glass table", "wooden table", "folding table", "patio table",
              "garden table", "foosball table", "pool table", "ping pong table", "table tennis table"],
    "dining table": ["dining table", "dinner table", "dining room table"],
    "coffee table": ["coffee table", "cocktail table", "coffee tables"],
    "side table": ["side table", "end table", "lamp table", "small table/stand", "stand/small table",
                   "bath side table", "accent table", "stand", "plant stand", "flower stand", "small table",
                   "telephone table", "console table", "pedestal"],
    "desk": ["desk", "computer desk", "office table", "counter desk", "writing desk", "drawer desk", "workstation",
             "secretary", "office desk", "study desk", "desk and chairs"],
    "nightstand": ["nightstand", "night stand", "bed table", "bedside table", "bedside cabinet", "bed stand",
                   "beside table", "bed cabinet", "night table", "bedroom table", "nightstands"],
    "dresser": ["dresser", "dressing table", "vanity table", "bureau", "makeup table"],
    "chest of drawers": ["chest of drawers", "chest of drawer", "drawers for clothes", "drawer chest"],
    "wardrobe": ["wardrobe", "armoire", "wardrobe closet"],
    "closet": ["closet", "closet area for hanging clothes", "walk in closet"],
    "shelf": ["shelf", "shelving", "storage shelving", "wall shelf", "high shelf", "shelf with clutter",
              "shelf /w clutter", "shelf clutter", "shelf cubby", "shop shelf", "recessed shelving",
              "fireplace shelf", "shelf with art", "shelf with cosmetics", "kitchen lower shelf", "kitchen shelf",
              "bathroom shelf", "bath shelf", "closet shelving", "closet shelf", "shower shelf", "shower soap shelf", "wall soap shelf",
              "soap dispenser shelf in shower", "shelves", "shelving unit", "floating shelf", "wall cubby",
              "shower wall cubby", "soap dish cubby", "whine shelf", "wine shelf", "storage shelf"],
    "bookshelf": ["bookshelf", "book shelf", "bookcase", "book rack", "book display", "bookstand",
                  "music album shelf", "bookshelves", "book case", "magazine rack"],
    "rack": ["rack", "dish rack", "tool rack", "wine rack", "storage rack", "spice rack", "shoe rack", "shoes rack",
             "rack with shoes", "shoe shelf", "shoe case", "shelf with shoes", "shoe cabinet", "clothes rack",
             "coat rack", "clothing stand", "dish dryer", "drying rack", "wine storage", "umbrella stand",
             "firewood holder", "racks", "towel rack"],
    "tv stand": ["tv stand", "media console", "entertainment set", "tv cabinet", "entertainment center",
                 "tv table", "tv unit", "media cabinet"],
    "counter": ["counter", "countertop", "kitchen counter", "kitchen top", "worktop", "countertop /otherroom",
                "surface", "bar", "bar counter", "bathroom counter", "washbasin counter", "bathroom countertop",
                "kitchen countertop", "counters", "wet bar", "vanity top", "kitchen worktop"],
    "kitchen island": ["kitchen island", "island", "kitchen island counter"],
    "sink": ["sink", "washbasin", "bath sink", "basin", "kitchen sink", "vessel sink", "sink/basin", "water basin",
             "wash basin", "bathroom sink", "sinks"],
    "bathtub": ["bathtub", "bath", "bath tub", "shower tub", "spa bathtub", "jacuzzi", "tub", "bathtubs"],
    "toilet": ["toilet", "toilet seat", "toilets", "toilet bowl"],
    "bed": ["bed", "bedframe", "bed frame", "bunk bed", "bed small", "massage bed", "double bed", "single bed",
            "beds", "bed base", "crib", "cradle", "dog bed", "pet bed", "cat bed", "bed for pet", "daybed",
            "sunbed", "lounger", "massage table"],
    "refrigerator": ["refrigerator", "fridge", "mini fridge", "freezer", "icebox", "refrigerators",
                     "wine fridge", "wine cooler"],
    "microwave": ["microwave", "microwave oven"],
    "oven": ["oven", "wall oven", "oven and stove", "oven range"],
    "stove": ["stove", "cooker", "stovetop", "range", "cooktop", "kitchen stove", "gas stove"],
    "dishwasher": ["dishwasher", "dish washer"],
    "washing machine": ["washing machine", "laundry machine", "washer-dryer", "washing machine and dryer", "washer",
                        "clothes dryer", "dryer", "cloth dryer", "tumble dryer"],
    "fireplace": ["fireplace", "mantel", "mantle", "mantelpiece", "fireplace mantel"],
    "trash can": ["trash can", "trashcan", "bin", "dustbin", "recycle bin", "garbage can", "waste bin",
                  "wastebasket", "garbage bin", "trash bin", "recycling bin"],
    "laundry basket": ["laundry basket", "clothes hamper", "hamper", "basket with clothes", "laundry hamper"],
    "chest": ["chest", "trunk", "firewood chest", "blanket chest", "toy chest", "strongbox", "safe"],
    "cart": ["cart", "trolley", "drawer cart", "kitchen cart", "serving cart"],
    "piano": ["piano", "keyboard piano", "grand piano", "upright piano"],
    "ironing board": ["ironing board", "iron board"],
}

# Names that belong to no class even where a fallback (plural, word order, the ``category`` column) would give
# one: structural parts, fixtures on walls and ceilings, floor coverings, and graspable-sounding names that mean a
# fixed thing. The scan reports list them as unmapped; they are never targets or receptacles.
NO_CLASS: list[str] = [
    # structure
    "wall", "floor", "ceiling", "door", "door frame", "doorframe", "window", "window frame", "beam",
    "support beam", "column", "pillar", "stairs", "stair", "staircase", "stair step", "step", "railing",
    "handrail", "banister", "balustrade", "roof", "arch", "archway", "doorway", "door knob", "doorknob",
    "door handle", "door hinge", "partition", "wall panel", "paneling", "molding", "baseboard", "skirting board",
    "ceiling molding", "parapet", "rafter", "landing", "skylight", "window glass", "window sill", "windowsill",
    "stairs railing", "staircase handrail", "ledge wall", "niche", "recessed wall", "doorpost", "door window",
    "sliding door", "garage door", "closet door", "cabinet door", "kitchen cabinet door", "shower wall",
    "shower floor", "shower door", "shower ceiling", "bath wall", "ceiling wall", "wall /otherroom",
    "floor /otherroom", "ceiling /otherroom", "window /otherroom", "door /otherroom", "patio", "terrace",
    "balcony", "pavement", "grass", "lawn", "fence", "gate", "tree", "bush", "shrubbery", "pool", "platform",
    "chimney", "duct", "air duct", "ceiling duct", "pipe", "ceiling pipe", "plumbing",
    # fixtures and things fixed to walls and ceilings
    "lamp", "ceiling lamp", "wall lamp", "chandelier", "light", "light fixture", "ceiling light", "floor lamp",
    "sconce", "lighting", "lampshade", "lamp shade", "ceiling fan", "picture", "painting", "photo", "poster",
    "artwork", "art frame", "painting frame", "wall hanging decoration", "wall decoration", "mirror", "mirror frame",
    "wall clock", "grandfather clock", "curtain", "window curtain", "shower curtain", "curtain rod", "curtain rail",
    "curtain bar", "blinds", "window shade", "window shutter", "shutter", "shutters", "shade", "tv", "wall tv",
    "led tv", "television", "radiator", "heater", "vent", "ventilation", "air vent", "ceiling vent", "air conditioner",
    "air conditioning", "range hood", "ventilation hood", "kitchen extractor", "extractor hood", "smoke detector",
    "fire alarm", "smoke alarm", "alarm", "sensor", "thermostat", "switch", "light switch", "socket", "outlet",
    "electric outlet", "electric box", "electrical box", "fuse box", "tap", "faucet", "bath faucet", "showerhead",
    "shower", "shower cabin", "shower head", "shower dial", "shower knob", "shower tap", "shower hose",
    "shower rail", "shower rod", "towel bar", "towel ring", "toilet paper dispenser", "toilet paper holder",
    "paper towel dispenser", "towel rail", "closet rod", "clothes hanger rod", "hook", "wall hanger", "board",
    "whiteboard", "bulletin board", "sign", "wall sign", "exit sign", "calendar", "hunting trophy", "wall statue",
    "photo mount", "boiler", "furnace", "water heater", "fire sprinkler", "sprinkler", "security camera",
    "doormat", "rug", "carpet", "mat", "floor mat", "bath mat", "bathmat", "shower mat", "bathroom rug", "elevator",
    "display", "screen", "projector screen", "handle", "knob", "button", "frame", "wall electronics",
    # too big to carry, or not an object
    "unknown", "object", "objects", "clutter", "misc", "remove", "void", "appliance", "kitchen appliance", "device",
    "machine", "product", "products", "kitchen countertop item", "kitchen countertop items", "countertop item",
    "bathroom accessory", "case", "pad", "bicycle", "car", "motorcycle", "person", "cat", "dog", "treadmill",
    "exercise bike", "exercise equipment", "gym equipment", "exercise machine", "drum", "sheet", "cover",
    "washing machine door", "furniture", "seat", "mail box", "mailbox", "aquarium", "fish tank", "christmas tree",
]


# --------------------------------------------------------------------------------------------------------------

def _read_counts(ref: Path) -> Counter:
    counts: Counter = Counter()
    with open(ref / "HM3D_CountsOfObjectTypes.csv", encoding="utf-8", newline="") as f:
        next(f)
        for i, line in enumerate(f, 2):
            line = line.strip()
            if not line:
                continue
            name, _, n = line.rpartition(";")
            if not name or not n.strip().isdigit():
                raise SystemExit(f"{ref / 'HM3D_CountsOfObjectTypes.csv'}:{i}: expected 'name;count', got {line!r}")
            counts[normalize(name)] += int(n)
    return counts


def _read_mapping(path: Path, raw_col: str, cat_col: str, mp_col: str) -> list[tuple[str, str, str]]:
    with open(path, encoding="utf-8", newline="") as f:
        reader = csv.DictReader(f, delimiter="\t")
        missing = {raw_col, cat_col, mp_col} - set(reader.fieldnames or [])
        if missing:
            raise SystemExit(f"{path}: missing columns {sorted(missing)} (has {reader.fieldnames})")
        return [(r[raw_col].strip(), (r[cat_col] or "").strip(), (r[mp_col] or "").strip()) for r in reader]


class _Members:
    """Member name -> class, with the same fallbacks as the loader (without noise words, order-insensitive,
    no spaces, singular/plural). Keys shared by different classes (or a class and NO_CLASS) are dropped from the
    fallback tables, so a fallback never guesses between two classes."""

    NONE = ""

    def __init__(self, classes: dict[str, list[str]]):
        self.exact: dict[str, str] = {}
        for cls, members in classes.items():
            for m in [cls, *members]:
                k = normalize(m)
                if k in self.exact and self.exact[k] != cls:
                    raise SystemExit(f"curation error: {m!r} is listed under both {self.exact[k]!r} and {cls!r}")
                self.exact[k] = cls
        for m in NO_CLASS:
            k = normalize(m)
            if k in self.exact:
                raise SystemExit(f"curation error: {m!r} is in NO_CLASS and in class {self.exact[k]!r}")
            self.exact[k] = self.NONE
        self.sorted = self._derive(lambda k: normalize(k, sort_tokens=True))
        self.compact = self._derive(compact)

    def _derive(self, fn):
        groups = defaultdict(set)
        for k, v in self.exact.items():
            groups[fn(k)].add(v)
        return {k: next(iter(v)) for k, v in groups.items() if len(v) == 1}

    def find_exact(self, name: str):
        key = normalize(name)
        for k in (key, drop_noise(key)):
            if k and k in self.exact:
                return self.exact[k], "exact" if k == key else "noise"
        return None

    def _derived(self, key: str):
        for k in (key, drop_noise(key)):
            if not k:
                continue
            if normalize(k, sort_tokens=True) in self.sorted:
                return self.sorted[normalize(k, sort_tokens=True)], "order"
            if compact(k) in self.compact:
                return self.compact[compact(k)], "spaces"
        return None

    def find_fallback(self, name: str):
        """The loader's fallbacks: word order and spaces, then singular/plural variants through every step."""
        key = normalize(name)
        hit = self._derived(key) if key else None
        if hit is not None:
            return hit
        for var in number_variants(key):
            hit = self.find_exact(var) or self._derived(var)
            if hit is not None:
                return hit[0], "number"
        return None


def classify(members: _Members, raw: str, category: str):
    """(class or '', via) for a raw row: exact matches first (the raw name, then the cleaned category), then the
    fallbacks (word order, spaces, singular/plural) in the same order."""
    for find in (members.find_exact, members.find_fallback):
        for what, name in (("raw", raw), ("category", category)):
            hit = find(name)
            if hit is not None:
                return hit[0], f"{what}:{hit[1]}"
    return "", "none"


def build(ref: Path) -> dict[str, list[list[str]]]:
    """The rows of every data file, keyed by file name (header row first)."""
    ref = Path(ref)
    for cls in TARGETS:
        if cls in RECEPTACLES:
            raise SystemExit(f"curation error: {cls!r} is both a target and a receptacle")
    if len(TARGETS) != N_TARGETS or len(RECEPTACLES) != N_RECEPTACLES:
        raise SystemExit(f"curation error: {len(TARGETS)} targets / {len(RECEPTACLES)} receptacles, "
                         f"want {N_TARGETS} / {N_RECEPTACLES}")
    role_of = {**{c: "target" for c in TARGETS}, **{c: "receptacle" for c in RECEPTACLES}}
    members = _Members({**TARGETS, **RECEPTACLES})

    counts = _read_counts(ref)
    hm3d = _read_mapping(ref / "hm3dsem_category_mappings.tsv", "raw_category", "category", "mpcat40")
    mp3d = _read_mapping(ref / "mp3d_category_mapping.tsv", "raw_category", "category", "mpcat40")

    files: dict[str, list[list[str]]] = {}
    key_votes: dict[str, Counter] = defaultdict(Counter)  # normalised key -> class votes ('' = no class)
    freq: Counter = Counter()
    mpcat: dict[str, Counter] = defaultdict(Counter)
    hm3d_raw_seen = set()
    for source, rows in (("hm3d", hm3d), ("mp3d", mp3d)):
        out = [["raw_category", "category", "mpcat40", "class", "role", "via"]]
        for raw, cat, mp in rows:
            cls, via = classify(members, raw, cat)
            out.append([raw, cat, mp, cls, role_of.get(cls, ""), via])
            if normalize(raw):
                key_votes[normalize(raw)][cls] += 1
            if normalize(cat):
                key_votes[normalize(cat)][classify(members, cat, cat)[0]] += 1
            if cls and mp:
                mpcat[cls][mp] += counts.get(normalize(raw), 0) if source == "hm3d" else 0
            if source == "hm3d":
                hm3d_raw_seen.add(normalize(raw))
                if cls and normalize(raw) in counts:
                    freq[cls] += counts[normalize(raw)]
        files[f"{source}_raw.tsv"] = out
    # count names that are not in the HM3D mapping table (a few dozen) through the members directly
    for name, n in counts.items():
        if name not in hm3d_raw_seen:
            hit = members.find_exact(name) or members.find_fallback(name)
            if hit and hit[0]:
                freq[hit[0]] += n

    # merged key table: a key maps to its class when every row with that key agrees; else the curated member wins,
    # else the most frequent class (a source whose category column names a class beats one that names none);
    # conflicts are reported with --verbose
    merged: dict[str, str] = {}
    conflicts = []
    for k, votes in key_votes.items():
        if len(votes) == 1:
            merged[k] = next(iter(votes))
            continue
        cur = members.exact.get(k)
        named = Counter({c: n for c, n in votes.items() if c})
        pick = cur if cur is not None else named.most_common(1)[0][0]
        merged[k] = pick
        conflicts.append((k, dict(votes), pick))
    for k, cls in members.exact.items():
        merged[k] = cls
    # rows whose raw key resolved differently in the merged table take the merged class, so lookup(raw) agrees
    for fname in ("hm3d_raw.tsv", "mp3d_raw.tsv"):
        for row in files[fname][1:]:
            k = normalize(row[0])
            if k and merged.get(k, row[3]) != row[3]:
                row[3] = merged[k]
                row[4] = role_of.get(row[3], "")
                row[5] = "merged"

    files["aliases.tsv"] = [["key", "class"]] + [[k, merged[k]] for k in sorted(merged)]
    by_class: dict[str, set] = defaultdict(set)
    for k, cls in merged.items():
        if cls:
            by_class[cls].add(k)
    for fname, group in (("targets.tsv", TARGETS), ("receptacles.tsv", RECEPTACLES)):
        rows = []
        for cls in group:
            mp = mpcat[cls].most_common(1)[0][0] if mpcat[cls] else ""
            rows.append([cls, str(freq[cls]), mp, "|".join(sorted(by_class[cls] - {cls}))])
        rows.sort(key=lambda r: (-int(r[1]), r[0]))
        files[fname] = [["name", "frequency", "mpcat40", "aliases"]] + rows
    files["_conflicts"] = [[k, repr(v), p] for k, v, p in sorted(conflicts)]
    return files


def _tsv(rows: list[list[str]]) -> str:
    for r in rows:
        for c in r:
            if "\t" in c or "\n" in c:
                raise SystemExit(f"cannot write {c!r}: TAB or newline in a field")
    return "".join("\t".join(r) + "\n" for r in rows)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m ltrrie.vocab.build", description=__doc__.split("\n\n")[0])
    p.add_argument("reference", type=Path, help="folder with the HM3D / MP3D reference tables")
    p.add_argument("--out", type=Path, default=Path(__file__).parent / "data")
    p.add_argument("--check", action="store_true", help="exit 1 if the files in --out differ from a fresh build")
    p.add_argument("-v", "--verbose", action="store_true", help="print conflicts and fallback mappings")
    a = p.parse_args(argv)
    files = build(a.reference)
    conflicts = files.pop("_conflicts")
    if a.verbose:
        for c in conflicts:
            print("conflict:", *c, file=sys.stderr)
    stale = []
    for name, rows in files.items():
        text = _tsv(rows)
        path = a.out / name
        if a.check:
            if not path.exists() or path.read_text(encoding="utf-8") != text:
                stale.append(name)
        else:
            a.out.mkdir(parents=True, exist_ok=True)
            path.write_text(text, encoding="utf-8")
    if a.check:
        for s in stale:
            print(f"stale: {a.out / s}")
        return 1 if stale else 0
    n_alias = len(files["aliases.tsv"]) - 1
    print(f"wrote {len(files)} files to {a.out}: {len(files['targets.tsv']) - 1} targets, "
          f"{len(files['receptacles.tsv']) - 1} receptacles, {n_alias} alias keys, {len(conflicts)} conflicts")
    return 0


if __name__ == "__main__":
    sys.exit(main())

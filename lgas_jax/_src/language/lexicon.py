"""Word lists of the language front end (paper §III-B): directions, colours, sizes, shapes, names.

Pure Python, no spaCy: both parsing backends and the grounding share these tables, so that the
trained pipeline and the rule-based fallback read a prompt the same way.

Directions. ``DIRECTIONS`` fixes the integer direction ids that data generation stores:
0 left (+y), 1 right (-y), 2 behind (+x, deeper into the shelf), 3 front (-x, toward the robot).
A direction is (name, axis, sign, keywords); to add one (e.g. "above": axis 2, sign +1) append a
row to ``_DIRECTION_TABLE``: ids of the existing ones do not change and ``roi_box`` handles any
axis/sign. The paper finds "tokens whose synonyms include a directional word"; the keywords are
those synonyms, and the words around them ("to the ... of", "on the ...-hand side of",
"in back of", "at the rear of") are claimed generically (see ``parse.find_directions``).
"""

from __future__ import annotations

from lgas_jax._src.scene import catalog

# name, world axis (0 x, 1 y, 2 z), sign along it, keywords (tuples of lower-case tokens)
_DIRECTION_TABLE = (
    ("left", 1, +1, (("left",), ("leftward",), ("leftwards",), ("lefthand",))),
    ("right", 1, -1, (("right",), ("rightward",), ("rightwards",), ("righthand",))),
    ("behind", 0, +1, (("behind",), ("back",), ("rear",), ("beyond",), ("far", "side"),
                       ("backside",), ("further", "back"), ("farther", "back"))),
    ("front", 0, -1, (("front",), ("near", "side"), ("fore",), ("ahead",), ("before",))),
)
DIRECTIONS: tuple[str, ...] = tuple(row[0] for row in _DIRECTION_TABLE)
DIRECTION_AXIS: tuple[int, ...] = tuple(row[1] for row in _DIRECTION_TABLE)
DIRECTION_SIGN: tuple[int, ...] = tuple(row[2] for row in _DIRECTION_TABLE)
DIRECTION_KEYWORDS: dict[tuple[str, ...], str] = {
    kw: row[0] for row in _DIRECTION_TABLE for kw in row[3]}

# Keywords that take the anchor right after them ("behind the can"); the others need "of"/"from"
# ("left of the can", "in front of the can") and without it describe or select ("the left can").
PREPOSITION_KEYWORDS = frozenset({"behind", "beyond", "before"})

# Spatial words a person may use that we do not support (yet): a clear error beats a guess.
UNSUPPORTED_DIRECTIONS = frozenset({
    "above", "below", "under", "underneath", "beneath", "over", "top", "atop", "bottom",
    "around", "inside", "within", "among", "up", "down", "upward", "downward", "opposite",
    "across", "along"})
# Words that place a region next to an object without saying on which side ("beside the mug",
# "to the side of the mug"): as a region we ask which side; after an object they relate it
# ("the bottle next to the mug").
SIDE_WORDS = frozenset({"beside", "next", "near", "nearby", "close", "closer", "side", "by",
                        "alongside", "adjacent"})
DIRECTION_HINT = "left of, right of, behind, or in front of"
REGION_HINT = ("left of, right of, behind or in front of an object (or two of them: \"behind "
               "and to the left of\"), between two objects, or a part of the shelf (\"the back "
               "of the shelf\", \"the whole shelf\")")
# How messages say "<direction> <object>".
DIRECTION_PHRASE = {"left": "to the left of", "right": "to the right of", "behind": "behind",
                    "front": "in front of"}

# Words claimed with a direction keyword: before it ("to the", "on the", "at the", "in") and
# after it ("-hand side of", "of", "from").
DIRECTION_PREFIX = frozenset({"to", "on", "at", "in", "towards", "toward", "from"})
DIRECTION_SUFFIX_1 = frozenset({"hand", "most"})  # "right-hand", "left-most"
# Words that only stress a direction ("the far left", "at the very back").
DIRECTION_STRESS = frozenset({"far", "very", "extreme", "outer"})
DIRECTION_SUFFIX_2 = frozenset({"side", "sides", "part", "end", "corner", "half", "edge",
                                "section", "wall"})
DIRECTION_SUFFIX_3 = frozenset({"of", "from"})
# "right" is an intensifier before another direction ("right behind", "right in front of").
INTENSIFIER_NEXT = frozenset({"next", "beside", "by", "there", "here", "now", "away", "above",
                              "below", "under", "over", "near", "at", "into", "inside"})

# ---- referring expressions: words that single out one of several look-alikes --------------
# "the leftmost can" -> the can furthest left; "the rearmost box" -> the one furthest back.
SUPERLATIVE_DIRECTIONS = {"leftmost": "left", "rightmost": "right", "frontmost": "front",
                          "foremost": "front", "backmost": "behind", "rearmost": "behind",
                          "hindmost": "behind", "furthermost": "behind"}
# "furthest/farthest" + a direction ("the can furthest to the left") selects along it.
FARTHEST = frozenset({"furthest", "farthest", "farther", "further"})
ORDINALS = {"first": 0, "1st": 0, "second": 1, "2nd": 1, "third": 2, "3rd": 2, "fourth": 3,
            "4th": 3, "fifth": 4, "5th": 4, "last": 0}
# What "closest to ..." / "farthest from ..." measure from when it is not an object: the
# viewer, who looks into the shelf from its front (-x).
VIEWER_WORDS = frozenset({"me", "us", "you", "camera", "robot", "viewer", "front", "here",
                          "eye", "eyes", "lens"})
# Relations to another object that pick the closest ("the can next to the mug").
NEAR_WORDS = {("next", "to"): 2, ("close", "to"): 2, ("closest", "to"): 2, ("nearest", "to"): 2,
              ("adjacent", "to"): 2, ("alongside", "of"): 2, ("beside",): 1, ("besides",): 1,
              ("near",): 1, ("nearby",): 1, ("alongside",): 1, ("closest",): 1,
              ("nearest",): 1, ("by",): 1}
NEAREST = frozenset({"closest", "nearest", "closer", "nearer"})
# "the middle one", "the can in the centre": the median of an odd number along left-right.
MIDDLE_WORDS = frozenset({"middle", "center", "centre", "central", "midmost"})
BETWEEN_WORDS = frozenset({"between", "betwixt"})
SHELF_NOUNS = frozenset({"shelf", "shelves", "cabinet", "rack", "cupboard", "shelving",
                         "compartment"})
WHOLE_WORDS = frozenset({"whole", "entire", "all", "full", "complete", "everything"})
# A prompt that adds to the last region instead of replacing it ("and behind the mug too").
ADDITIVE_WORDS = frozenset({"too", "also", "additionally", "plus"})
# Fillers allowed between an object and what describes it ("the can that is on the left").
FILLERS = frozenset({"that", "which", "is", "'s", "are", "sitting", "standing", "placed",
                     "located", "lying", "right", "just", "directly", "immediately",
                     "counting", "starting", "seen", "as", "when", "looking", "viewed"})

# ---- object words ----------------------------------------------------------------------------
COLORS: dict[str, str] = {name: name for name in catalog.COLOR_NAMES}
COLORS.update({
    "gray": "grey", "silver": "grey", "violet": "purple", "lilac": "purple", "lavender": "purple",
    "magenta": "pink", "rose": "pink", "turquoise": "cyan", "teal": "cyan", "aqua": "cyan",
    "navy": "blue", "lime": "green", "olive": "green", "crimson": "red", "scarlet": "red",
    "maroon": "red", "gold": "yellow", "golden": "yellow", "ivory": "white", "cream": "white",
    "tan": "brown", "beige": "brown", "chocolate": "brown"})

# word -> (polarity +1 large / -1 small, measure "volume" | "height", relative)
# Plain words ("small") mean the catalog's large/small class first (paper §IV); comparatives and
# superlatives ("smaller", "smallest") always compare the objects that fit the other words.
SIZE_WORDS: dict[str, tuple[int, str, bool]] = {}
for _w in ("large", "big", "huge", "giant", "massive", "bulky"):
    SIZE_WORDS[_w] = (+1, "volume", False)
for _w in ("small", "little", "tiny", "mini", "miniature", "petite"):
    SIZE_WORDS[_w] = (-1, "volume", False)
for _w in ("larger", "bigger", "largest", "biggest"):
    SIZE_WORDS[_w] = (+1, "volume", True)
for _w in ("smaller", "smallest", "tinier", "tiniest", "littlest"):
    SIZE_WORDS[_w] = (-1, "volume", True)
SIZE_WORDS.update({"tall": (+1, "height", False), "high": (+1, "height", False),
                   "taller": (+1, "height", True), "tallest": (+1, "height", True),
                   "short": (-1, "height", False), "low": (-1, "height", False),
                   "shorter": (-1, "height", True), "shortest": (-1, "height", True)})
SIZE_WORD_OF = {True: "large", False: "small"}  # what describe() says for catalog.Item.large

# user word -> canonical shape word (catalog.Item.shape)
SHAPES: dict[str, str] = {}
for _shape, _words in (
        ("box", ("box", "cube", "cuboid", "cuboidal", "carton", "block", "brick", "package",
                 "packet", "rectangular", "boxy")),
        ("cylinder", ("cylinder", "cylindrical", "cylindric", "tube", "can", "tin", "canister")),
        ("ball", ("ball", "sphere", "spherical", "globe", "orb")),
        ("capsule", ("capsule", "pill", "rod", "stick"))):
    for _w in _words:
        SHAPES[_w] = _shape

# Words of the catalog's item names ("pringles", "can", "soda", ...), plus synonyms mapped to them.
NAME_WORDS = frozenset(w for it in catalog.CATALOG for w in it.name.split())
NAME_SYNONYMS: dict[str, str] = {
    "cup": "mug", "coke": "soda", "cola": "soda", "pop": "soda", "pringle": "pringles",
    "chips": "pringles", "crisps": "pringles", "flask": "thermos", "pen": "marker",
    "sharpie": "marker", "highlighter": "marker", "felt": "marker", "crate": "storage",
    "bin": "storage", "container": "storage", "seasoning": "spice", "shaker": "spice",
    "soap": "soap", "fruit": "orange", "tin": "can", "vase": "jar", "pot": "jar"}
for _w in NAME_WORDS:
    NAME_SYNONYMS.setdefault(_w, _w)

# Nouns that stand for "an object" without saying which ("the red one", "that thing").
GENERIC_HEADS = frozenset({"one", "thing", "object", "item", "stuff"})
# Adjectives that do not constrain the grounding: accepted, then ignored.
MODIFIERS = frozenset({
    "dark", "light", "bright", "pale", "deep", "shiny", "plastic", "metal", "metallic", "glass",
    "wooden", "paper", "empty", "full", "open", "closed", "round", "very", "really", "kind",
    "sort", "colored", "coloured", "upright", "fallen"})
DETERMINERS = frozenset({
    "the", "a", "an", "this", "that", "these", "those", "my", "your", "our", "its", "his", "her",
    "their", "some", "any", "each", "every", "another", "other", "same", "two", "both"})
PRONOUNS = frozenset({
    "i", "me", "you", "he", "she", "it", "we", "they", "them", "us", "him", "myself", "yourself",
    "itself", "what", "which", "who", "whatever", "something", "anything", "everything",
    "nothing", "there", "here", "one's", "'s", "'re", "'m", "'ll", "'d", "'ve"})
# Nouns of the region or the furniture, never the anchor ("the area behind the can").
REGION_NOUNS = frozenset({
    "area", "region", "space", "side", "part", "spot", "place", "zone", "view", "section",
    "portion", "shelf", "shelves", "cabinet", "rack", "cupboard", "scene", "camera", "robot",
    "image", "picture", "photo", "direction", "corner", "gap", "room", "way", "position",
    "location", "objects", "things", "items"})
# Function words and common verbs of a request: they end a noun phrase in the fallback parser.
FUNCTION_WORDS = frozenset({
    "show", "see", "look", "looking", "find", "tell", "check", "scan", "explore", "inspect",
    "examine", "view", "move", "go", "get", "give", "let", "take", "want", "like", "need", "would",
    "could", "should", "can", "will", "may", "might", "must", "shall", "do", "does", "did", "is",
    "are", "was", "were", "be", "been", "being", "am", "have", "has", "had", "please", "thanks",
    "thank", "and", "or", "but", "so", "then", "because", "while", "where", "when", "why", "how",
    "if", "of", "for", "with", "by", "about", "into", "onto", "at", "in", "on", "to", "from", "up",
    "not", "n't", "no", "ca", "wo", "lies", "lie", "lying", "hidden", "hide", "hiding", "hides",
    "blocking", "out", "just", "also", "now", "again", "right", "straight",
    "better", "good", "closer", "close", "quick", "quickly", "exactly", "directly", "immediately",
    "somewhere", "anywhere", "everywhere", "camera", "photograph", "capture", "focus", "point",
    "turn", "pan", "zoom", "search", "reveal", "uncover", "discover", "is", "there's", "what's",
    "hey", "ok", "okay", "robot", "kindly", "mind", "able", "try", "clear", "visible", "seen",
    "lies", "located", "placed", "put", "sitting", "sits", "stands", "whats",
    "happening", "going", "inside", "i'd", "i'm", "let's", "than", "as", "also", "too", "yes",
    "counting", "starting", "viewed"})

# A handful of very common English words, only to tell "not English" from "no direction".
COMMON_ENGLISH = frozenset({
    "the", "a", "an", "of", "to", "in", "on", "at", "is", "are", "me", "you", "i", "it", "what",
    "show", "see", "look", "please", "can", "could", "would", "and", "or", "this", "that", "there",
    "here", "where", "for", "with", "my", "your", "be", "do", "does", "find", "tell", "want",
    "hello", "hi", "thanks", "yes", "no", "not", "object", "thing", "side", "area", "some"})


def singular(word: str, known) -> str:
    """Singular of ``word`` when that is a ``known`` word ("boxes" -> "box"); else ``word``.

    Only strips plural endings that lead to a known word, so "pringles" and "glass" stay.
    """
    if word in known:
        return word
    for suffix, repl in (("ies", "y"), ("es", ""), ("s", "")):
        if word.endswith(suffix) and len(word) > len(suffix) + 1:
            stem = word[: -len(suffix)] + repl
            if stem in known:
                return stem
    return word


def object_vocabulary(extra=()) -> frozenset:
    """Every word that can name or qualify an object; ``extra`` adds a scene's own words."""
    return frozenset(COLORS) | frozenset(SIZE_WORDS) | frozenset(SHAPES) | frozenset(
        NAME_SYNONYMS) | GENERIC_HEADS | frozenset(w.lower() for w in extra)


OBJECT_VOCABULARY = object_vocabulary()
# Nouns that can head an object phrase (a fallback noun phrase ends at the last of these).
NOUN_VOCABULARY = frozenset(SHAPES) | frozenset(NAME_SYNONYMS) | GENERIC_HEADS

# Words after which "can" is the noun ("the leftmost can", "the other can"), not the verb.
BEFORE_NOUN = (frozenset(SUPERLATIVE_DIRECTIONS) | frozenset(ORDINALS) | NEAREST | FARTHEST
               | MIDDLE_WORDS | {"left", "right", "front", "back", "rear", "lefthand",
                                 "righthand", "most"})

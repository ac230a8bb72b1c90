"""The one error type of the language front end (paper §III-B; docs/DESIGN.md, "Reliability")."""

from __future__ import annotations

# Machine-readable reasons, so a UI or a data pipeline can react without parsing the message.
KINDS = (
    "type",                   # not a string
    "empty",                  # empty or whitespace only
    "too_long",               # longer than MAX_PROMPT_CHARS
    "no_words",               # only digits, symbols, emoji
    "not_english",            # no English word recognised
    "no_direction",           # no direction word
    "unsupported_direction",  # "above", "next to", ... (not one of DIRECTIONS)
    "multiple_directions",    # two different directions
    "no_anchor",              # no object named
    "unknown_object",         # words that match no object of the scene
    "no_match",               # each word fits something, the combination fits nothing
    "ambiguous",              # several objects fit equally well
    "indescribable",          # describe(): identical objects, no words tell them apart
    "empty_roi",              # the ROI holds no interior voxel
    "empty_scene",            # the scene has no active object
)


class PromptError(ValueError):
    """A prompt that cannot be turned into an ROI; ``str(err)`` says what to change.

    kind: one of ``KINDS``; candidates: object slots involved (ambiguous matches);
    words: the words at fault (unknown words, clashing directions).
    """

    def __init__(self, message: str, kind: str, candidates: tuple = (), words: tuple = ()):
        if kind not in KINDS:  # a programming error in this package, not a user error
            raise AssertionError(f"unknown PromptError kind {kind!r}")
        super().__init__(message)
        self.kind = kind
        self.candidates = tuple(int(c) for c in candidates)
        self.words = tuple(words)

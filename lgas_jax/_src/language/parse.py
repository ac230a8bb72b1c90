"""Prompt -> Command: the anchor phrase and the direction of a request (paper §III-B).

Paper rule: the anchor is the object of a preposition (``pobj``) or a direct object (``dobj``);
the direction is the token whose synonyms include a directional word. We keep that rule for the
trained pipeline and repair its known slips with the lexicon (the small English model tags
"can" in "the Pringles can" as a modal verb, and may cut a noun phrase short). The rule-based
fallback finds the same noun phrases lexically: runs of object words, closed by function words.
Both then pick the phrase with the same preferences (``anchor.choose``): they read prompts alike.
"""

from __future__ import annotations

import dataclasses
import unicodedata

from lgas_jax._src.language import backends, lexicon as lx
from lgas_jax._src.language.anchor import choose, classes, parsed_phrases, runs, trim
from lgas_jax._src.language.errors import PromptError

MAX_PROMPT_CHARS = 1000
EXAMPLE = '"show me behind the red box"'


@dataclasses.dataclass(frozen=True)
class Command:
    """A parsed prompt. text: the cleaned prompt; direction: one of ``DIRECTIONS``;
    anchor_words: lower-case singular words of the anchor phrase, determiners dropped
    (("small", "red", "box")); anchor_text: that phrase as written; backend: 'spacy' | 'rules'."""

    text: str
    direction: str
    anchor_words: tuple[str, ...]
    anchor_text: str
    backend: str

    @property
    def direction_index(self) -> int:
        """Integer id of the direction, its index in ``DIRECTIONS``."""
        return lx.DIRECTIONS.index(self.direction)


def clean_prompt(text) -> str:
    """Validate and normalise a prompt (Unicode NFKC, plain quotes, single spaces).

    Raises PromptError: not a string, too long, empty, no letters.
    """
    if isinstance(text, bytes):
        try:
            text = text.decode("utf-8")
        except UnicodeDecodeError as err:
            raise PromptError(f"The prompt is not valid UTF-8 text ({err}).", "type") from None
    if not isinstance(text, str):
        raise PromptError(f"The prompt must be text (str), got {type(text).__name__}.", "type")
    if len(text) > MAX_PROMPT_CHARS:  # before NFKC, which can only make it longer
        raise PromptError(
            f"The prompt is too long ({len(text)} characters, at most {MAX_PROMPT_CHARS}). Say "
            f"in one short sentence where to look, e.g. {EXAMPLE}.", "too_long")
    text = unicodedata.normalize("NFKC", text)
    text = text.replace("\u2019", "'").replace("\u2018", "'").replace("`", "'")
    # control and format characters (zero-width, bidi, NUL) would split or glue words
    text = "".join(" " if unicodedata.category(ch)[0] in "CZ" else ch for ch in text)
    text = " ".join(text.split())
    if not text:
        raise PromptError(f"The prompt is empty. Say where to look, e.g. {EXAMPLE}.", "empty")
    if not any(ch.isalpha() for ch in text):
        raise PromptError(
            f"The prompt {_quote(text)} has no words, only digits, symbols or emoji. Say in "
            f"words where to look, e.g. {EXAMPLE}.", "no_words")
    return text


def _quote(text: str, n: int = 80) -> str:
    return '"' + (text if len(text) <= n else text[: n - 3] + "...") + '"'


# ---- directions ------------------------------------------------------------------------------
_KEYWORDS = sorted(lx.DIRECTION_KEYWORDS, key=len, reverse=True)  # longest match first


def find_directions(toks) -> list[tuple[int, int, str]]:
    """Direction phrases as (start, end, name), positions into ``toks`` (end exclusive).

    A keyword ("left", "rear", "far side") claims the words around it: "to the", "on the",
    "at the", "in" before; "-hand", "side", "of" after. "right" right before another direction
    or "next"/"here"/"now"... is an intensifier ("right behind the can"), not a direction.
    """
    norms = [t.norm for t in toks]
    n, found, i = len(norms), [], 0
    while i < n:
        for kw in _KEYWORDS:
            if tuple(norms[i: i + len(kw)]) == kw:
                found.append([i, i + len(kw), i, i + len(kw), lx.DIRECTION_KEYWORDS[kw]])
                i += len(kw)
                break
        else:
            i += 1
    for m in found:
        a, b = m[0], m[1]
        for words in (lx.DIRECTION_SUFFIX_1, lx.DIRECTION_SUFFIX_2, lx.DIRECTION_SUFFIX_3):
            if b < n and norms[b] in words:
                b += 1
        if a > 0 and norms[a - 1] == "the":
            a -= 1
        if a > 0 and norms[a - 1] in lx.DIRECTION_PREFIX:
            a -= 1
        m[0], m[1] = a, b
    starts = {m[0] for m in found}
    kept = []
    for a, b, ka, kb, name in found:
        if name == "right" and a == ka and b == kb:  # bare "right": maybe not a direction
            nxt = norms[kb] if kb < n else ""
            if kb in starts or nxt in lx.INTENSIFIER_NEXT or (ka > 0 and norms[ka - 1] == "all"):
                continue
        kept.append((a, b, name))
    return kept


def _direction(toks, text: str):
    spans = find_directions(toks)
    names = sorted({s[2] for s in spans}, key=lx.DIRECTIONS.index)
    if len(names) > 1:
        raise PromptError(
            f"The prompt {_quote(text)} names more than one direction ({', '.join(names)}). Ask "
            f"for one direction at a time, e.g. {EXAMPLE}.", "multiple_directions",
            words=tuple(names))
    if names:
        return names[0], spans
    norms = [t.norm for t in toks]
    unsupported = [w for w in norms if w in lx.UNSUPPORTED_DIRECTIONS]
    if unsupported:
        raise PromptError(
            f"The direction {_quote(unsupported[0])} in {_quote(text)} is not supported. Use "
            f"{lx.DIRECTION_HINT} an object, e.g. {EXAMPLE}.", "unsupported_direction",
            words=tuple(unsupported))
    # "not English" when few words are English (German "was", "ist" must not pass as English)
    known = lx.COMMON_ENGLISH | lx.FUNCTION_WORDS | lx.OBJECT_VOCABULARY | lx.PRONOUNS
    words = [w for w in norms if any(ch.isalpha() for ch in w)]
    if sum(lx.singular(w, known) in known for w in words) < 0.4 * len(words):
        raise PromptError(
            f"I could not recognise enough English words in {_quote(text)}. Prompts must be in "
            f"English, e.g. {EXAMPLE}.", "not_english")
    raise PromptError(
        f"No direction found in {_quote(text)}. Say where to look relative to an object: "
        f"{lx.DIRECTION_HINT} it, e.g. {EXAMPLE}.", "no_direction")


def _command(toks, text, backend, vocab) -> Command:
    direction, spans = _direction(toks, text)
    claimed = {j for a, b, _ in spans for j in range(a, b)}
    cls = classes(toks, claimed, vocab)
    lexical = [trim(r, toks, cls, vocab) for r in runs(cls)]
    phrase = choose(lexical, spans, cls)
    if backend == "spacy":
        parsed = choose(parsed_phrases(toks, cls, vocab), spans, cls)
        # keep the parse unless it found no object word and the lexicon did
        if parsed is not None and (phrase is None or any(cls[j] == "vocab" for j in parsed)
                                   or not any(cls[j] == "vocab" for j in phrase)):
            phrase = parsed
    if phrase is None:
        raise PromptError(
            f"No object named in {_quote(text)}. Say which object to look "
            f"{lx.DIRECTION_PHRASE[direction]}, e.g. {EXAMPLE}.", "no_anchor")
    words = tuple(lx.singular(toks[j].norm, vocab) for j in phrase if cls[j] in ("vocab", "word"))
    surface = " ".join(toks[j].text for j in phrase)
    return Command(text=text, direction=direction, anchor_words=words, anchor_text=surface,
                   backend=backend)


def parse_prompts(texts, *, backend: str = "auto", vocabulary=(), errors: str = "raise"):
    """Parse many prompts (spaCy ``nlp.pipe`` batches them). Returns a list of Command; with
    ``errors='return'`` a bad prompt gives its PromptError in its place instead of raising.

    vocabulary: extra object words (a scene's own names) the fallback should treat as objects.
    """
    if errors not in ("raise", "return"):
        raise ValueError(f"errors must be 'raise' or 'return', got {errors!r}")
    backend = backends.resolve_backend(backend)
    vocab = lx.object_vocabulary(vocabulary) if vocabulary else lx.OBJECT_VOCABULARY
    cleaned, out = [], []
    for t in texts:
        try:
            cleaned.append(clean_prompt(t))
        except PromptError as err:
            if errors == "raise":
                raise
            cleaned.append(err)
    good = [c for c in cleaned if isinstance(c, str)]
    toks = iter(backends.tokenize(good, backend))
    for c in cleaned:
        if isinstance(c, PromptError):
            out.append(c)
            continue
        try:
            out.append(_command(next(toks), c, backend, vocab))
        except PromptError as err:
            if errors == "raise":
                raise
            out.append(err)
    return out


def parse_prompt(text, *, backend: str = "auto", vocabulary=()) -> Command:
    """Paper §III-B: the anchor phrase and the direction of one prompt.

    backend: 'auto' (trained pipeline if installed, else the rule-based fallback with a logged
    warning), 'spacy' (trained pipeline; RuntimeError if none), 'rules' (force the fallback).
    Raises PromptError (empty, too long, no words, not English, no / several / unsupported
    direction, no anchor) with a message saying what to change.
    """
    return parse_prompts([text], backend=backend, vocabulary=vocabulary)[0]

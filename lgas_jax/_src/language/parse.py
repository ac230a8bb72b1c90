"""Prompt -> Command: the anchor phrase and the direction of a request (paper §III-B).

Paper rule: the anchor is the object of a preposition (``pobj``) or a direct object (``dobj``);
the direction is the token whose synonyms include a directional word. We keep that rule for the
trained pipeline and repair its known slips with the lexicon (the small English model tags
"can" in "the Pringles can" as a modal verb, and may cut a noun phrase short). The rule-based
fallback finds the same noun phrases lexically: runs of object words, closed by function words.
Both then read the phrases, direction groups and markers with one grammar
(``structure.Grammar``): they read prompts alike, including the forms beyond the paper
(look-alikes, relations, compound directions, "between", shelf parts, follow-ups).
"""

from __future__ import annotations

import dataclasses
import unicodedata

from lgas_jax._src.language import backends, lexicon as lx
from lgas_jax._src.language.anchor import classes, parsed_phrases, runs, trim
from lgas_jax._src.language.errors import PromptError
from lgas_jax._src.language.structure import Grammar, Item, Ref, find_markers

MAX_PROMPT_CHARS = 1000
# The example of messages that know no scene; a scene's own example (``ground.example_prompt``)
# replaces it wherever a scene is at hand (roi_from_prompt, run_episode, SensingSession).
EXAMPLE = "show me behind the red box"


@dataclasses.dataclass(frozen=True)
class Command:
    """A parsed prompt. text: the cleaned prompt; direction: the region's name (one of
    ``DIRECTIONS``; "behind+left" for a compound; "between"; for a shelf part its directions
    or "whole"; "" for a follow-up that keeps the previous region); anchor_words: lower-case
    singular words of the (first) anchor phrase, determiners dropped (("small", "red",
    "box")); anchor_text: that phrase as written; backend: 'spacy' | 'rules'.

    kind: 'object' (anchor + directions), 'between' (two anchors), 'shelf' (a part of the
    shelf, no anchor) or 'same' (a follow-up without a region word: the previous one);
    directions: the direction names (an intersection when two); refs: the anchors' referring
    expressions (``Ref``); additive: the prompt adds to the previous region ("... too").
    """

    text: str
    direction: str
    anchor_words: tuple[str, ...]
    anchor_text: str
    backend: str
    kind: str = "object"
    directions: tuple[str, ...] = ()
    refs: tuple[Ref, ...] = ()
    additive: bool = False

    @property
    def direction_index(self) -> int:
        """Integer id of a single direction, its index in ``DIRECTIONS``."""
        if self.direction not in lx.DIRECTIONS:
            raise ValueError(f"the prompt's region {self.direction!r} is not one direction "
                             f"(kind {self.kind!r}); use .directions")
        return lx.DIRECTIONS.index(self.direction)


def region_name(kind: str, directions) -> str:
    """How Command/Roi name a region: 'behind', 'behind+left', 'between', 'whole'."""
    if kind == "between":
        return "between"
    if kind == "shelf" and not directions:
        return "whole"
    return "+".join(directions)


def clean_prompt(text, example: str = EXAMPLE) -> str:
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
            f"in one short sentence where to look, e.g. \"{example}\".", "too_long")
    text = unicodedata.normalize("NFKC", text)
    text = text.replace("\u2019", "'").replace("\u2018", "'").replace("`", "'")
    # control and format characters (zero-width, bidi, NUL) would split or glue words
    text = "".join(" " if unicodedata.category(ch)[0] in "CZ" else ch for ch in text)
    text = " ".join(text.split())
    if not text:
        raise PromptError(f"The prompt is empty. Say where to look, e.g. \"{example}\".", "empty")
    if not any(ch.isalpha() for ch in text):
        raise PromptError(
            f"The prompt {_quote(text)} has no words, only digits, symbols or emoji. Say in "
            f"words where to look, e.g. \"{example}\".", "no_words")
    return text


def _quote(text: str, n: int = 80) -> str:
    return '"' + (text if len(text) <= n else text[: n - 3] + "...") + '"'


# ---- directions ------------------------------------------------------------------------------
# keywords by their first word, longest first ("far side" before "far")
_KEYWORDS: dict[str, list[tuple[str, ...]]] = {}
for _kw in sorted(lx.DIRECTION_KEYWORDS, key=len, reverse=True):
    _KEYWORDS.setdefault(_kw[0], []).append(_kw)


def find_directions(toks) -> list[tuple[int, int, str, int, int]]:
    """Direction phrases as (start, end, name, keyword start, keyword end), positions into
    ``toks`` (ends exclusive).

    A keyword ("left", "rear", "far side") claims the words around it: "to the", "on the",
    "at the", "in", "to its" before; "-hand", "side", "corner", "of" after. "right" right
    before another direction or "next"/"here"/"now"... is an intensifier ("right behind the
    can"), not a direction.
    """
    norms = [t.norm for t in toks]
    n, found, i = len(norms), [], 0
    while i < n:
        for kw in _KEYWORDS.get(norms[i], ()):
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
        while a > 0 and norms[a - 1] in lx.DIRECTION_STRESS:
            a -= 1
        if a > 0 and norms[a - 1] in ("the", "its", "their"):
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
        kept.append((a, b, name, ka, kb))
    return kept


def _direction_items(toks) -> list[Item]:
    """Direction groups: adjacent phrases, or phrases joined by "and", read as one
    ("behind and to the left of", "back left"). data: (names, takes an object, "its",
    "from the ..." form, region noun ("end", "corner"))."""
    norms = [t.norm for t in toks]
    groups = []
    for a, b, name, ka, kb in find_directions(toks):
        takes = (b > kb and norms[b - 1] in lx.DIRECTION_SUFFIX_3) or (
            b == kb and norms[ka] in lx.PREPOSITION_KEYWORDS)
        poss = any(w in ("its", "their") for w in norms[a:ka])
        from_form = norms[a] == "from"
        noun = any(w in lx.DIRECTION_SUFFIX_2 for w in norms[kb:b])
        cur = [a, b, (name,), takes, poss, from_form, noun]
        if groups:
            g = groups[-1]
            gap = norms[g[1]:a]
            if not from_form and not g[5] and (gap == [] and not g[3] or gap in (
                    ["and"], [",", "and"], [","], ["&"])):
                groups[-1] = [g[0], b, g[2] + (name,), takes, g[4] or poss, False,
                              g[6] or noun]
                continue
        groups.append(cur)
    return [Item("dir", g[0], g[1], (g[2], g[3], g[4], g[5], g[6])) for g in groups]


def _error_unreadable(toks, text, reading, example):
    """The PromptError of a prompt without a usable region."""
    norms = [t.norm for t in toks]
    if reading.kind == "two_anchors":
        return PromptError(
            f"The prompt {_quote(text)} names two objects for one direction. Ask about one "
            f'object at a time (or the region between two: "between A and B"), e.g. '
            f'"{example}".', "multiple_anchors")
    if reading.kind == "multiple":
        names = sorted(set(reading.directions), key=lx.DIRECTIONS.index)
        return PromptError(
            f"The prompt {_quote(text)} names more than one region ({', '.join(names)}). Ask "
            f'for one region at a time (two directions on different axes may be combined: '
            f'"behind and to the left of"), e.g. \"{example}\".', "multiple_directions",
            words=tuple(names))
    if reading.side_word:
        return PromptError(
            f"{_quote(reading.side_word)} in {_quote(text)} does not say on which side to "
            f"look. Say which side: {lx.DIRECTION_HINT} the object, e.g. \"{example}\".",
            "unsupported_direction", words=(reading.side_word,))
    unsupported = [w for w in norms if w in lx.UNSUPPORTED_DIRECTIONS]
    if unsupported:
        return PromptError(
            f"The direction {_quote(unsupported[0])} in {_quote(text)} is not supported. "
            f"Supported: {lx.REGION_HINT}, e.g. \"{example}\".", "unsupported_direction",
            words=tuple(unsupported))
    # "not English" when few words are English (German "was", "ist" must not pass as English)
    known = lx.COMMON_ENGLISH | lx.FUNCTION_WORDS | lx.OBJECT_VOCABULARY | lx.PRONOUNS
    words = [w for w in norms if any(ch.isalpha() for ch in w)]
    if sum(lx.singular(w, known) in known for w in words) < 0.4 * len(words):
        return PromptError(
            f"I could not recognise enough English words in {_quote(text)}. Prompts must be in "
            f"English, e.g. \"{example}\".", "not_english")
    return PromptError(
        f"No direction found in {_quote(text)}. Say where to look relative to an object: "
        f"{lx.DIRECTION_HINT} it, e.g. \"{example}\" (also: between two objects, or a part "
        "of the shelf).", "no_direction")


def _phrases(toks, cls, vocab, backend):
    """Object phrases (token positions), in order: the fallback's runs; with the trained
    pipeline its pobj/dobj/noun phrases, plus runs it missed."""
    lexical = [trim(r, toks, cls, vocab) for r in runs(cls)]
    if backend != "spacy":
        return lexical
    has_vocab = lambda p: any(cls[j] == "vocab" for j in p)
    parsed = [p for p in parsed_phrases(toks, cls, vocab)]
    out = []
    for lp in lexical:
        over = [p for p in parsed if set(p) & set(lp)]
        # keep the parse unless it found no object word and the lexicon did
        best = max(over, key=len) if over else None
        out.append(best if best is not None and (has_vocab(best) or not has_vocab(lp))
                   else lp)
    out += [p for p in parsed if has_vocab(p) and not any(set(p) & set(q) for q in out)]
    out = sorted({tuple(p): p for p in out}.values(), key=lambda p: p[0])
    kept = []
    for p in out:  # overlapping phrases: the earlier one wins
        if not kept or p[0] > kept[-1][-1]:
            kept.append(p)
    return kept


def _command(toks, text, backend, vocab, example=EXAMPLE, follow_up=False) -> Command:
    dirs = _direction_items(toks)
    taken = {j for it in dirs for j in range(it.a, it.b)}
    markers = find_markers([t.norm for t in toks], taken, {it.a: k for k, it in enumerate(dirs)})
    claimed = taken | {j for it in markers for j in range(it.a, it.b)}
    cls = classes(toks, claimed, vocab)
    nps = [Item("np", p[0], p[-1] + 1, (tuple(p),)) for p in _phrases(toks, cls, vocab, backend)]
    items = sorted(dirs + markers + nps, key=lambda it: (it.a, it.b))
    reading = Grammar(toks, cls, items, vocab).read()
    if reading.kind in ("multiple", "two_anchors") or (reading.kind == "same" and not (
            follow_up and reading.refs and not reading.side_word
            and not any(t.norm in lx.UNSUPPORTED_DIRECTIONS for t in toks))):
        raise _error_unreadable(toks, text, reading, example)
    if reading.kind == "object":
        axes = [lx.DIRECTION_AXIS[lx.DIRECTIONS.index(d)] for d in reading.directions]
        if len(set(axes)) < len(axes) or len(axes) > 2:
            raise _error_unreadable(toks, text, reading._replace(kind="multiple"), example)
        if not reading.refs:
            phrase = " ".join(lx.DIRECTION_PHRASE[d] for d in reading.directions)
            raise PromptError(
                f"No object named in {_quote(text)}. Say which object to look {phrase}, e.g. "
                f"\"{example}\".", "no_anchor")
    if reading.kind == "shelf":
        if any(it.kind == "sel" for it in items):  # "the middle of the shelf"
            word = next(t.text for t in toks if t.norm in lx.MIDDLE_WORDS or t.norm in
                        lx.SUPERLATIVE_DIRECTIONS) if any(
                t.norm in lx.MIDDLE_WORDS | set(lx.SUPERLATIVE_DIRECTIONS) for t in toks) \
                else "that part"
            raise PromptError(
                f"{_quote(word)} of the shelf in {_quote(text)} is not a part we support. "
                f"Supported: {lx.REGION_HINT}, e.g. \"{example}\".", "unsupported_direction",
                words=(word,))
        axes = [lx.DIRECTION_AXIS[lx.DIRECTIONS.index(d)] for d in reading.directions]
        if len(set(axes)) < len(axes):
            raise _error_unreadable(toks, text, reading._replace(kind="multiple"), example)
    first = reading.refs[0] if reading.refs else Ref()
    return Command(text=text, direction=region_name(reading.kind, reading.directions),
                   anchor_words=first.words, anchor_text=first.text, backend=backend,
                   kind=reading.kind, directions=tuple(reading.directions),
                   refs=tuple(reading.refs), additive=reading.additive)


def parse_prompts(texts, *, backend: str = "auto", vocabulary=(), errors: str = "raise",
                  example: str = EXAMPLE, follow_up: bool = False):
    """Parse many prompts (spaCy ``nlp.pipe`` batches them). Returns a list of Command; with
    ``errors='return'`` a bad prompt gives its PromptError in its place instead of raising.

    vocabulary: extra object words (a scene's own names) the fallback should treat as objects;
    example: the prompt messages suggest (``ground.example_prompt`` of the scene at hand);
    follow_up: a previous request exists, so a prompt without a region word ("the other
    one", "what about the mug?") keeps its region (kind 'same') instead of being refused.
    """
    if errors not in ("raise", "return"):
        raise ValueError(f"errors must be 'raise' or 'return', got {errors!r}")
    backend = backends.resolve_backend(backend)
    vocab = lx.object_vocabulary(vocabulary) if vocabulary else lx.OBJECT_VOCABULARY
    cleaned, out = [], []
    for t in texts:
        try:
            cleaned.append(clean_prompt(t, example))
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
            out.append(_command(next(toks), c, backend, vocab, example, follow_up))
        except PromptError as err:
            if errors == "raise":
                raise
            out.append(err)
    return out


def parse_prompt(text, *, backend: str = "auto", vocabulary=(), example: str = EXAMPLE,
                 follow_up: bool = False) -> Command:
    """Paper §III-B: the anchor phrase and the direction of one prompt, extended to
    referring expressions that single out look-alikes, compound directions, "between A and
    B", parts of the shelf and follow-ups (see ``Command``).

    backend: 'auto' (trained pipeline if installed, else the rule-based fallback with a logged
    warning), 'spacy' (trained pipeline; RuntimeError if none), 'rules' (force the fallback).
    Raises PromptError (empty, too long, no words, not English, no / several / unsupported
    direction, no anchor) with a message saying what to change; ``example`` and
    ``follow_up`` as in ``parse_prompts``.
    """
    return parse_prompts([text], backend=backend, vocabulary=vocabulary, example=example,
                         follow_up=follow_up)[0]

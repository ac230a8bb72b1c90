"""Candidate anchor phrases of a tokenised prompt and the choice among them (paper §III-B).

Trained pipeline: the phrase of each ``pobj``/``dobj`` token (the paper's rule), then of other
nouns, grown over adjacent object words the parser cut off. Fallback: runs of object words,
closed by function words, pronouns and punctuation. Both then go through the same grammar
(``structure.Grammar``), which picks the anchors among them.
"""

from __future__ import annotations

from lgas_jax._src.language import lexicon as lx


def classes(toks, claimed, vocab) -> list[str]:
    """Per token: 'punct', 'claimed' (direction), 'det', 'mod' (ignorable adjective),
    'stop' (function word, pronoun, region noun, number), 'vocab' (object word), 'word'
    (unknown word: maybe an object we do not know, reported by the grounding)."""
    out = []
    for j, t in enumerate(toks):
        w = lx.singular(t.norm, vocab)
        if t.punct:
            c = "punct"
        elif j in claimed:
            c = "claimed"
        elif w == "can":
            # "the can", "red can", "Pringles can" are the noun; "I can see", "Can you" the verb
            prev = toks[j - 1].norm if j else ""
            c = "vocab" if (prev in lx.DETERMINERS or lx.singular(prev, vocab) in vocab
                            or prev in lx.BEFORE_NOUN) else "stop"
        elif w in lx.DETERMINERS:
            c = "det"
        elif w in vocab:
            c = "vocab"
        elif w in lx.MODIFIERS:
            c = "mod"
        elif (w in lx.PRONOUNS or w in lx.FUNCTION_WORDS or w in lx.REGION_NOUNS
              or not any(ch.isalpha() for ch in w)):
            c = "stop"
        else:
            c = "word"
        out.append(c)
    return out


def runs(cls) -> list[list[int]]:
    """Fallback noun phrases: maximal runs of object/unknown words and modifiers (token
    positions), each with at least one word that is not a modifier."""
    found, cur = [], []
    for j, c in enumerate(cls + ["punct"]):
        if c in ("vocab", "word", "mod"):
            cur.append(j)
        elif cur:
            found.append(cur)
            cur = []
    return [r for r in found if any(cls[j] != "mod" for j in r)]


def trim(run, toks, cls, vocab):
    """Cut a run after its last object noun ("red can quickly" -> "red can"); a run without one
    stays whole, so "red toaster" reaches the grounding and is reported as unknown."""
    nouns = lx.NOUN_VOCABULARY | (vocab - lx.OBJECT_VOCABULARY)  # + a scene's own words
    last = [k for k, j in enumerate(run)
            if cls[j] == "vocab" and lx.singular(toks[j].norm, vocab) in nouns]
    return run[: last[-1] + 1] if last else run


def parsed_phrases(toks, cls, vocab) -> list[list[int]]:
    """Trained pipeline: the phrase of each pobj/dobj head (paper), then of other nouns, each
    grown over adjacent object words the parser left out ("the Pringles" + "can")."""
    pos = {t.i: j for j, t in enumerate(toks)}
    words = [j for j in range(len(toks)) if cls[j] in ("vocab", "word")]
    heads = [j for j in words if toks[j].dep in ("pobj", "dobj")]
    heads += [j for j in words if toks[j].tag.startswith("NN") and j not in heads]
    phrases = []
    for h in heads:
        left = pos.get(toks[h].left_edge, h)
        a = h
        # left: the head's own modifiers (subtree), and any object word right before them
        while a > 0 and (cls[a - 1] == "vocab"
                         or (a - 1 >= left and cls[a - 1] in ("word", "mod"))):
            a -= 1
        b = h + 1  # right: object words the parser hung elsewhere ("can" read as a modal)
        while b < len(toks) and cls[b] == "vocab":
            b += 1
        phrase = list(range(a, b))
        if phrase not in phrases:
            phrases.append(phrase)
    return phrases

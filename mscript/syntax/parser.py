"""Text in, :class:`~mscript.syntax.ast.Script` out (or a ScriptError).

The only module that imports lark. The grammar is ``grammar/motion.lark``
(LALR(1)); the LALR tables are cached by lark between processes, so a cold
``mscript check`` stays light.
"""

from __future__ import annotations

import dataclasses
import re
import threading
from functools import lru_cache

from lark import Lark, Token, Transformer, v_args
from lark.exceptions import (
    LarkError,
    UnexpectedCharacters,
    UnexpectedEOF,
    UnexpectedInput,
    UnexpectedToken,
    VisitError,
)
from lark.indenter import DedentError, Indenter

from mscript.errors import Diagnostic, ScriptError, Span, register_source
from mscript.resources import grammar_path
from mscript.syntax import ast as A

__all__ = ["parse"]


class _MotionIndenter(Indenter):
    NL_type = "_NL"
    OPEN_PAREN_types: list[str] = []
    CLOSE_PAREN_types: list[str] = []
    INDENT_type = "_INDENT"
    DEDENT_type = "_DEDENT"
    tab_len = 8


_TRANSFORMER = None
_LOCK = threading.Lock()


@lru_cache(maxsize=1)
def _parser() -> Lark:
    global _TRANSFORMER
    _TRANSFORMER = _ToAst()
    return Lark(
        grammar_path().read_text(encoding="utf-8"),
        parser="lalr",
        lexer="contextual",
        postlex=_MotionIndenter(),
        keep_all_tokens=True,
        maybe_placeholders=False,
        transformer=_TRANSFORMER,
        cache=True,  # the LALR tables, in the temp folder, keyed by grammar and options
    )


_NUMBER_RE = re.compile(r"([+-]?(?:\d+(?:\.\d+)?|\.\d+))([A-Za-z]+|%)?")

# What the user sees for each terminal lark may expect.
_FRIENDLY = {
    "NAME": "a name",
    "NUMBER": "a number",
    "STRING": 'a file name in double quotes ("...")',
    "_NL": "the end of the line",
    "_INDENT": "an indented block",
    "_DEDENT": "the end of the block",
    "$END": "the end of the file",
    "BEHAVIOUR": "'behaviour'",
    "COLON": "':'",
    "COMMA": "','",
    "EQUAL": "'='",
    "__ANON_0": "'..'",
}


_LAYOUT = frozenset({"_NL", "_INDENT", "_DEDENT"})


class _ToAst(Transformer):
    """Builds AST nodes while lark parses (an inline LALR transformer).

    The parser keeps every token (``keep_all_tokens``), so a node's span runs
    from its first token to its last one that is not layout (newline,
    indent, dedent): exact, without lark's position propagation.
    ``file`` is set before each parse (under ``_LOCK``).
    """

    file = "<string>"

    # -- helpers
    def _tok_span(self, tok: Token) -> Span:
        return Span(self.file, tok.line, tok.column, tok.end_line, tok.end_column)

    def _node_span(self, children) -> Span:
        first = children[0]
        fs = first.span if not isinstance(first, Token) else None
        if fs is not None:
            line, col = fs.line, fs.column
        else:
            line, col = first.line, first.column
        for last in reversed(children):
            if isinstance(last, Token):
                if last.type in _LAYOUT:
                    continue
                return Span(self.file, line, col, last.end_line, last.end_column)
            return Span(self.file, line, col, last.span.end_line, last.span.end_column)
        return Span(self.file, line, col, line, col + 1)

    def _ident(self, tok: Token) -> A.Ident:
        span = self._tok_span(tok)
        if str(tok) in A.KEYWORDS:
            raise ScriptError(
                f"'{tok}' is a keyword and cannot be used as a name",
                span,
                f"choose another name, e.g. '{tok}_1'",
            )
        return A.Ident(str(tok), span)

    def _str(self, tok: Token) -> A.Str:
        return A.Str(str(tok)[1:-1], self._tok_span(tok))

    def _qty(self, tok: Token) -> A.Quantity:
        m = _NUMBER_RE.fullmatch(str(tok))
        assert m is not None  # the grammar's NUMBER guarantees it
        return A.Quantity(float(m.group(1)), m.group(2), m.group(1), self._tok_span(tok))

    @staticmethod
    def _of(children, type_: str) -> list[Token]:
        return [c for c in children if isinstance(c, Token) and c.type == type_]

    @staticmethod
    def _nodes(children) -> list:
        return [c for c in children if not isinstance(c, Token)]

    # -- statements
    def start(self, children):
        return tuple(self._nodes(children))

    def robot_builtin(self, c):
        return A.RobotBuiltin(self._ident(self._of(c, "NAME")[0]), span=self._node_span(c))

    def robot_urdf(self, c):
        a, b = self._of(c, "STRING")
        return A.RobotUrdf(self._str(a), self._str(b), span=self._node_span(c))

    def use_stmt(self, c):
        return A.Use(self._str(self._of(c, "STRING")[0]), span=self._node_span(c))

    def action_stmt(self, c):
        limbs = trim = None
        transforms = []
        for item in self._nodes(c):
            if isinstance(item, A.Limbs):
                limbs = item
            elif isinstance(item, A.Trim):
                trim = item
            else:
                transforms.append(item)
        return A.Action(self._ident(self._of(c, "NAME")[0]), self._str(self._of(c, "STRING")[0]),
                        limbs, trim, tuple(transforms), span=self._node_span(c))

    def using(self, c):
        return A.Limbs(tuple(str(t) for t in self._of(c, "NAME")), self._node_span(c))

    def trim(self, c):
        a, b = self._of(c, "NUMBER")
        return A.Trim(self._qty(a), self._qty(b), self._node_span(c))

    def alias_stmt(self, c):
        return A.Alias(self._ident(self._of(c, "NAME")[0]), self._nodes(c)[0], span=self._node_span(c))

    def behaviour_stmt(self, c):
        return A.Behaviour(self._ident(self._of(c, "NAME")[0]), tuple(self._nodes(c)),
                           spelling=str(c[0]), span=self._node_span(c))

    def scenario_stmt(self, c):
        return A.Scenario(self._ident(self._of(c, "NAME")[0]), tuple(self._nodes(c)),
                          span=self._node_span(c))

    def stochastic_stmt(self, c):
        return A.Stochastic(self._ident(self._of(c, "NAME")[0]), self._qty(self._of(c, "NUMBER")[0]),
                            tuple(self._nodes(c)), span=self._node_span(c))

    def learn_item(self, c):
        return A.LearnItem(tuple(self._nodes(c)), span=self._node_span(c))

    def file_source(self, c):
        return A.FileSource(self._str(c[0]), self._node_span(c))

    def motion_source(self, c):
        return A.MotionSource(c[0], self._node_span(c))

    def seed_item(self, c):
        return A.SeedItem(self._qty(self._of(c, "NUMBER")[0]), span=self._node_span(c))

    def vigilance_item(self, c):
        return A.VigilanceItem(self._qty(self._of(c, "NUMBER")[0]), span=self._node_span(c))

    def play_stmt(self, c):
        return A.Play(self._nodes(c)[0], span=self._node_span(c))

    # -- steps and motions
    def motion_step(self, c):
        return A.MotionStep(c[0], span=self._node_span(c))

    def hold_step(self, c):
        return A.HoldStep(self._qty(self._of(c, "NUMBER")[0]), span=self._node_span(c))

    def together_step(self, c):
        return A.TogetherStep(tuple(self._nodes(c)), span=self._node_span(c))

    def motion(self, c):
        return A.Motion(self._ident(c[0]), tuple(c[1:]), self._node_span(c))

    def rotate(self, c):
        names = self._of(c, "NAME")
        axis = A.Ident(str(names[0]), self._tok_span(names[0])) if names else None
        return A.Rotate(self._qty(c[1]), axis, self._node_span(c))

    def scale(self, c):
        return A.Scale(self._qty(c[1]), self._node_span(c))

    def mirror(self, c):
        return A.Mirror(self._node_span(c))

    def speed(self, c):
        return A.Speed(self._qty(c[1]), self._node_span(c))

    def repeat(self, c):
        return A.Repeat(self._qty(c[1]), self._node_span(c))

    def reversed(self, c):
        return A.Reversed(self._node_span(c))

    def lasting(self, c):
        return A.Lasting(self._qty(c[1]), self._node_span(c))


# -- comments and blank lines -------------------------------------------------

def _scan_layout(text: str) -> tuple[dict[int, tuple[int, str]], set[int]]:
    """Comments by line (column, text) and the set of blank line numbers.

    A ``#`` inside a string is not a comment; strings cannot span lines.
    """
    comments: dict[int, tuple[int, str]] = {}
    blanks: set[int] = set()
    for no, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            blanks.add(no)
            continue
        in_str = False
        for col, ch in enumerate(line):
            if ch == '"':
                in_str = not in_str
            elif ch == "#" and not in_str:
                comments[no] = (col + 1, line[col:].rstrip())
                break
    return comments, blanks


def _header_line(node) -> int:
    return node.span.line if node.span else 0


def _last_line(node) -> int:
    """The last line of a node's own text (not its block's body)."""
    if isinstance(node, (A.Behaviour, A.Scenario, A.Stochastic, A.TogetherStep)):
        return node.span.line
    return node.span.end_line if node.span else 0


class _Attacher:
    """Gives each comment to the node it stands before or ends the line of."""

    def __init__(self, comments: dict[int, tuple[int, str]], blanks: set[int]) -> None:
        self.comments = comments
        self.blanks = blanks
        self.lines = sorted(comments)
        self.pos = 0

    def _take_before(self, line: int) -> tuple[str, ...]:
        out = []
        while self.pos < len(self.lines) and self.lines[self.pos] < line:
            out.append(self.comments[self.lines[self.pos]][1])
            self.pos += 1
        return tuple(out)

    def _take_trailing(self, node) -> str | None:
        last = _last_line(node)
        if self.pos < len(self.lines) and self.lines[self.pos] == last:
            col, text = self.comments[last]
            if node.span and col > node.span.column:
                self.pos += 1
                return text
        return None

    def _blank_before(self, line: int, n_comments: int) -> bool:
        # a blank line directly above the node or above its leading comments
        first = line - n_comments
        return (first - 1) in self.blanks

    def node(self, node, top: bool = False):
        """Set the comments of a node just built by the parser (and of its
        steps). The nodes are frozen; this runs before ``parse`` returns
        them, while nothing else holds a reference, hence ``object.__setattr__``."""
        setattr_ = object.__setattr__
        if not self.lines:
            if top:
                setattr_(node, "blank_before", (_header_line(node) - 1) in self.blanks)
            return node
        before = self._take_before(_header_line(node))
        trailing = self._take_trailing(node)
        if before:
            setattr_(node, "comments", before)
        if trailing:
            setattr_(node, "trailing", trailing)
        if top:
            setattr_(node, "blank_before", self._blank_before(_header_line(node), len(before)))
        if isinstance(node, (A.Behaviour, A.Scenario)):
            for s in node.steps:
                self.node(s)
        elif isinstance(node, A.TogetherStep):
            for s in node.children:
                self.node(s)
        elif isinstance(node, A.Stochastic):
            for s in node.items:
                self.node(s)
        return node

    def rest(self) -> tuple[str, ...]:
        return self._take_before(10**9)


# -- errors -------------------------------------------------------------------

def _describe_expected(expected: set[str], parser: Lark) -> str:
    names = []
    for term in sorted(expected):
        if term in _FRIENDLY:
            names.append(_FRIENDLY[term])
            continue
        try:
            pattern = parser.get_terminal(term).pattern
        except KeyError:
            names.append(term.lower())
            continue
        if pattern.type == "str":
            names.append(f"'{pattern.value}'")
        else:
            names.append(term.lower())
    names = sorted(set(names), key=lambda s: (not s.startswith("'"), s))
    if len(names) > 12:
        names = names[:12] + ["..."]
    if len(names) == 1:
        return names[0]
    return ", ".join(names[:-1]) + " or " + names[-1]


def _token_text(tok: Token) -> str:
    if tok.type == "_NL":
        return "the end of the line"
    if tok.type == "_INDENT":
        return "an indented line"
    if tok.type == "_DEDENT":
        return "the end of the block"
    if tok.type == "$END":
        return "the end of the file"
    return f"'{tok}'"


def _syntax_error(exc: UnexpectedInput, file: str, text: str, parser: Lark) -> ScriptError:
    lines = text.splitlines()
    if isinstance(exc, UnexpectedCharacters):
        line, col = exc.line, exc.column
        ch = text[exc.pos_in_stream] if exc.pos_in_stream < len(text) else ""
        span = Span.point(file, line, col)
        if ch == '"':
            return ScriptError("unterminated string: a file name needs a closing '\"' on the same line",
                               span)
        src = lines[line - 1] if 0 < line <= len(lines) else ""
        word = re.match(r"[A-Za-z_][A-Za-z0-9_]*", src[col - 1:])
        if word and word.group(0) != word.group(0).lower():
            w = word.group(0)
            return ScriptError(f"names are lower case: '{w}' is not a valid name",
                               Span.point(file, line, col, len(w)), f"write '{w.lower()}'")
        if ch == "\t":
            return ScriptError("tab character: use spaces", span)
        shown = repr(ch)[1:-1] if ch else "end of file"
        return ScriptError(f"unexpected character '{shown}'", span,
                           "names are [a-z_][a-z0-9_]*, numbers may carry a unit (2s, 30deg, 80%)")
    if isinstance(exc, UnexpectedToken):
        tok = exc.token
        expected = set(exc.expected) | set(getattr(exc, "accepts", None) or ())
        if tok.type in ("_DEDENT", "$END") or tok.line is None:
            # place the caret at the end of the last real line
            line = len(lines) if lines else 1
            while line > 1 and not lines[line - 1].strip():
                line -= 1
            src = lines[line - 1] if lines else ""
            span = Span.point(file, line, max(len(src.rstrip()), 0) + 1)
        elif tok.type == "_NL":
            line = tok.line
            src = lines[line - 1] if 0 < line <= len(lines) else ""
            stripped = src.split("#", 1)[0].rstrip() if '"' not in src else src.rstrip()
            span = Span.point(file, line, len(stripped) + 1)
        elif tok.type == "_INDENT":
            line = (tok.line or 1) + 1
            while line <= len(lines) and not lines[line - 1].strip():
                line += 1
            src = lines[line - 1] if 0 < line <= len(lines) else ""
            indent = len(src) - len(src.lstrip())
            span = Span(file, line, 1, line, indent + 1)
            return ScriptError("unexpected indentation", span,
                               "only the steps of a block ending in ':' are indented")
        else:
            span = Span(file, tok.line, tok.column, tok.end_line or tok.line,
                        tok.end_column or tok.column + 1)
        want = _describe_expected(expected, parser)
        hint = None
        if "_INDENT" in expected:
            want = "an indented block of steps after the line ending in ':'"
            hint = "the body of a block is indented under the line that ends in ':'"
        elif "COLON" in expected:
            hint = "a block header ends in ':'"
        elif tok.type == "NAME" and str(tok) in ("left", "right", "both", "upper"):
            hint = "limbs follow 'using', e.g. 'using left arm'"
        elif tok.type == "NUMBER" and "NUMBER" not in expected:
            hint = None
        return ScriptError(f"expected {want}, found {_token_text(tok)}", span, hint)
    if isinstance(exc, UnexpectedEOF):
        line = max(len(lines), 1)
        return ScriptError("unexpected end of file", Span.point(file, line, 1))
    return ScriptError(str(exc), Span.point(file, 1, 1))


def _check_tabs(file: str, text: str) -> list[Diagnostic]:
    out = []
    for no, line in enumerate(text.splitlines(), start=1):
        indent = line[: len(line) - len(line.lstrip(" \t"))]
        if "\t" in indent and line.strip():
            col = indent.index("\t") + 1
            out.append(Diagnostic("tab in indentation: indent with spaces",
                                  Span.point(file, no, col),
                                  "use 4 spaces per level ('mscript fmt' can't fix tabs for you)"))
    return out


def _dedent_error(exc: DedentError, file: str, text: str) -> ScriptError:
    # lark does not say where; find the first line whose indentation is not
    # one of the enclosing levels.
    stack = [0]
    for no, line in enumerate(text.splitlines(), start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        ind = len(line) - len(line.lstrip(" "))
        if ind > stack[-1]:
            stack.append(ind)
            continue
        prev = stack[-1]
        while ind < stack[-1]:
            stack.pop()
        if ind != stack[-1]:
            levels = sorted(set(stack + [prev]))
            return ScriptError("this line's indentation matches no outer block",
                               Span(file, no, 1, no, ind + 1),
                               "indent it like a line above: by "
                               + " or ".join(str(x) for x in levels) + " spaces")
    return ScriptError("inconsistent indentation", Span.point(file, 1, 1))


def parse(text: str, filename: str = "<string>") -> A.Script:
    """Parse a ``.motion`` text into a :class:`Script`.

    Raises :class:`~mscript.errors.ScriptError` with a span on the first
    syntax error (all tab-indentation errors are reported together).

    >>> parse('robot g1\\nplay wave\\n').statements[0].name.name
    'g1'
    """
    if not isinstance(text, str):
        raise ScriptError(f"expected a script text, got {type(text).__name__}")
    register_source(filename, text)
    tabs = _check_tabs(filename, text)
    if tabs:
        raise ScriptError(diagnostics=tabs)
    if "\x00" in text:
        line = text[: text.index("\x00")].count("\n") + 1
        raise ScriptError("this file contains a NUL byte: is it a binary file?",
                          Span.point(filename, line, 1))
    source = text if text.endswith("\n") else text + "\n"
    parser = _parser()
    comments, blanks = _scan_layout(text)
    try:
        with _LOCK:
            _TRANSFORMER.file = filename
            statements = parser.parse(source)
    except DedentError as exc:
        raise _dedent_error(exc, filename, text) from None
    except UnexpectedInput as exc:
        raise _syntax_error(exc, filename, text, parser) from None
    except VisitError as exc:  # pragma: no cover - inline callbacks raise directly
        if isinstance(exc.orig_exc, ScriptError):
            raise exc.orig_exc from None
        raise
    except LarkError as exc:  # pragma: no cover - any other lark complaint
        raise ScriptError(f"cannot parse: {exc}", Span.point(filename, 1, 1)) from None
    att = _Attacher(comments, blanks)
    statements = tuple(att.node(s, top=True) for s in statements)
    end = att.rest()
    end_blank = False
    if end:
        first_end = sorted(comments)[-len(end)]
        end_blank = (first_end - 1) in blanks
    return A.Script(filename, statements, end, end_blank)

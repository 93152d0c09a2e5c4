"""The quoting rule: where a `{var!q}` value falls in a step's bash command, found by a small
shell lexer, and the check that refuses one that is not a bare word."""

from __future__ import annotations

from hrirobust.core.errors import UsageError

_Quoted = tuple[int, str, str]
"""Where a `{name!q}` value starts in a command, its var's name, and the var it came through ("")."""


_UNSAFE = {
    "'": "inside single quotes", "$'": "inside $'...' quotes", '"': "inside double quotes",
    "((": "inside an arithmetic expression", "$[": "inside an arithmetic expression",
    "#": "in a comment", "<<": "in a here-document",
    "?": "after a 'case' inside a quoted $(...), which this check does not follow",
}
"""Frames of `shell_contexts` in which a quoted value is not one literal word."""
_INHERIT = ("(", "${", "[")
"""Frames that take their context from the frame that holds them (a subshell, `${...}`)."""
_BREAK = frozenset(" \t\n;&|()<>")
"""Characters after which a new shell word starts (where `#` begins a comment)."""


def shell_contexts(command: str, offsets: set[int]) -> dict[int, str]:
    """Where each offset of a bash command falls: "" in a bare word (outside any quotes, also
    inside `$(...)`), else what holds it ("inside double quotes", "in a comment", ...).

    A small lexer that follows quotes, backslashes, backquotes, `$(...)`, `${...}`, comments,
    arithmetic and here-documents, and no more grammar than that. Where it could be wrong it
    answers "not a bare word": all that follows a here-document counts as inside it.
    """
    found: dict[int, str] = {}
    stack = ["$("]  # open frames; "$(" (the command itself, $(...), <(...)) starts afresh

    def context() -> str:
        return next((_UNSAFE.get(f, "") for f in reversed(stack) if f not in _INHERIT), "")

    def word(w: str, i: int) -> bool:
        end = i + len(w)
        return command.startswith(w, i) and (end == len(command) or command[end] in _BREAK)

    heredoc = False  # a `<<` was read: its body starts at the next newline
    i, n = 0, len(command)
    while i < n:
        if i in offsets:
            found[i] = context()
        top, c, width = stack[-1], command[i], 1
        plain = context() == ""
        word_start = i == 0 or command[i - 1] in _BREAK
        if top in ("<<", "?"):
            pass  # to the end
        elif top == "'":
            if c == "'":
                stack.pop()
        elif top == "#":
            if c == "\n":
                stack.pop()
                if heredoc and context() == "":
                    stack.append("<<")
        elif c == "\\":
            width = 2  # the next character is literal (in $'...' too)
        elif top == "$'":
            if c == "'":
                stack.pop()
        elif c == "`":
            # bash ends backquotes at the next unescaped one and parses what is inside again
            j = i + 1
            while j < n and command[j] != "`":
                j += 2 if command[j] == "\\" else 1
            for k in range(i + 1, min(j + 1, n)):
                if k in offsets:
                    found[k] = "inside backquotes"
            width = j + 1 - i
        elif c == "$":
            for token in ("$((", "$(", "$[", "${", "$'"):
                if command.startswith(token, i) and (token != "$'" or top != '"'):
                    stack.append(token.replace("$((", "(("))
                    width = len(token)
                    break
        elif top == '"':
            if c == '"':
                stack.pop()
        elif c in "'\"":
            stack.append(c)
        elif c == "}" and top == "${":
            stack.pop()
        elif c in "<>" and command.startswith("(", i + 1) and plain:
            stack.append("$(")  # process substitution: a command of its own
            width = 2
        elif c == "<" and command.startswith("<<", i) and plain:
            width = 3 if command.startswith("<<<", i) else 2
            heredoc = heredoc or width == 2
        elif c == "(" and command.startswith("((", i) and word_start and plain:
            stack.append("((")
            width = 2
        elif c == "(":
            stack.append("(")
        elif c == ")" and top == "((" and command.startswith("))", i):
            stack.pop()
            width = 2
        elif c == ")" and top in ("(", "$(") and len(stack) > 1:
            stack.pop()
        elif c == "[" and top in ("$[", "["):
            stack.append("[")
        elif c == "]" and top in ("$[", "["):
            stack.pop()
        elif c == "#" and word_start and plain:
            stack.append("#")
        elif c == "\n" and heredoc and plain:
            stack.append("<<")
        elif plain and word_start and word("case", i) and any(f not in _INHERIT + ("$(",) for f in stack):
            # its patterns end in a bare `)`, which would look like the end of the $(...)
            stack.append("?")
        for j in range(i + 1, min(i + width, n)):  # a value glued to what was just read
            if j in offsets and not found.get(j):
                found[j] = "right after a backslash" if c == "\\" else f"right after {command[i:j]!r}"
        i += width
    for j in offsets:  # `$` glues a following value into a parameter name
        if j > 0 and command[j - 1] == "$" and not found.get(j):
            found[j] = "right after '$'"
    return found


def _check_quoting(command: str, quoted: list[_Quoted], where: str) -> None:
    """Refuse a `{name!q}` that is not a bare word of `command` (see the package's quoting rule)."""
    contexts = shell_contexts(command, {offset for offset, _, _ in quoted})
    for offset, name, via in quoted:
        context = contexts.get(offset, "")
        if context:
            through = f" (through var '{via}')" if via else ""
            word = f"{{{via}}}" if via else f"{{{name}!q}}"
            raise UsageError(
                f"{where}{{{name}!q}}{through} is {context} in its 'run' command, where its quotes "
                f"do not hold; {word} brings its own quotes, so write it as a bare word: "
                f"echo {word}, not echo \"{word}\""
            )

"""Reading the files a scene names: regular files only, of bounded size.

A FIFO or a terminal would block ``open``/``read`` forever and ``/dev/zero``
would be read without end, so every file is opened without blocking, checked
to be a regular file on the open descriptor (no race with a rename), and read
with a size limit. Every OS-level problem (missing file, dangling or looping
symlink, NUL byte, lone surrogate, over-long name, permissions) becomes a
short reason string for a SceneError.
"""
import errno
import os
import stat

QUOTE_CHARS = 200     # at most this many characters of rejected input in a message


def shorten(text, limit=QUOTE_CHARS):
    """`text` cut to about `limit` characters, saying how much was left out.

    Every message that quotes user input (a value, a key, a file name) goes
    through this, so that a 1e6-character key gives a short message."""
    # lone surrogates (from file names) would make the message unprintable
    text = str(text).encode("utf-8", "backslashreplace").decode("utf-8")
    if len(text) <= limit:
        return text
    return f"{text[:limit]}... ({len(text)} characters)"


def file_problem(path):
    """None if `path` names an existing regular file (symlinks followed),
    else a short reason ("no such file", "not a regular file (a FIFO)")."""
    try:
        st = os.stat(path)
    except (OSError, ValueError) as e:    # ValueError: NUL byte, lone surrogate
        return _reason(e)
    if not stat.S_ISREG(st.st_mode):
        return f"not a regular file ({_kind(st.st_mode)})"
    return None


def read_bounded(path, limit, what):
    """The bytes of the regular file `path`, at most `limit` of them.

    Returns (data, None) or (None, reason); `what` names the limit in the
    reason ("scene file")."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    except (OSError, ValueError) as e:
        return None, _reason(e)
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            return None, f"not a regular file ({_kind(st.st_mode)})"
        if st.st_size > limit:
            return None, f"{st.st_size} bytes is more than the {limit} bytes tracer reads for a {what}"
        chunks, n = [], 0
        while True:                       # the file may grow while being read
            b = os.read(fd, min(1 << 24, limit + 1 - n))
            if not b:
                break
            chunks.append(b)
            n += len(b)
            if n > limit:
                return None, f"more than the {limit} bytes tracer reads for a {what}"
        return b"".join(chunks), None
    except OSError as e:
        return None, _reason(e)
    finally:
        os.close(fd)


def _kind(mode):
    for test, name in ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a file"


def _reason(e):
    if isinstance(e, UnicodeError):
        return "the name is not valid text (a lone surrogate)"
    if isinstance(e, ValueError):
        return "the name contains a NUL byte"
    if e.errno == errno.ELOOP:
        return "symbolic link loop"
    if e.errno == errno.ENOENT:
        return "no such file (or a dangling symbolic link)"
    if e.errno == errno.ENAMETOOLONG:
        return "file name too long"
    return e.strerror or type(e).__name__

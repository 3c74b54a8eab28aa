"""How a recording gets where it goes: Arrow columns and row batches (`columns`), the stream and its
atomic file (`stream`, `files`), a child process that draws off the caller's path (`child`), live viewers
(`viewers`) and the choice of where to draw (`placement`)."""

"""What a recording draws: every drawing (`canvas.Drawing`) turns plain data into row batches, with no
I/O, and the transport sends them. Entity paths (`paths`), colours, geometry and the stored layouts
(`blueprint`) are shared by all drawings."""

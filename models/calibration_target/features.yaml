description: Chessboard inner corners in the target frame T (row-major, x fastest),
  metres.
pattern_inner_corners:
- 8
- 6
square: 0.0165

# Turns one file into a C++ header holding its bytes as a char array.
# Run as: cmake -DINPUT=<file> -DOUTPUT=<header> -DSYMBOL=<identifier> -P EmbedFile.cmake
# Bytes rather than a raw string literal, so no delimiter can ever clash with the .cl text.
file(READ "${INPUT}" hex HEX)
string(LENGTH "${hex}" hex_length)
math(EXPR byte_count "${hex_length} / 2")
string(REGEX REPLACE "([0-9a-f][0-9a-f])" "'\\\\x\\1'," bytes "${hex}")
file(WRITE "${OUTPUT}"
  "// Generated from ${INPUT} by cmake/EmbedFile.cmake. Do not edit.\n"
  "#pragma once\n"
  "inline constexpr char ${SYMBOL}[${byte_count} + 1] = {${bytes} '\\0'};\n")

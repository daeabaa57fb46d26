// cmake/tidy_headers.cpp: the translation unit `bash cmake/fec.sh tidy` runs clang-tidy on (the
// configuration is .clang-tidy). It includes every public header, the libcurl reasoner
// included, so that the checks see each header once.
#include "fec/fec.hpp"
#include "fec/grounding/http_reasoner.hpp"

# Builds the C++ height plugin against the committed ABI header.
CXX ?= c++
CXXFLAGS ?= -O2 -Wall -Wextra -std=c++17
ABI_INCLUDE ?= ../../core/abi/include

libheight_cpp.so: height.cpp $(ABI_INCLUDE)/priostack_abi.h
	$(CXX) $(CXXFLAGS) -shared -fPIC -I$(ABI_INCLUDE) -o $@ height.cpp

clean:
	rm -f libheight_cpp.so
.PHONY: clean

# A project outside centernet3d-cl that uses its installed package: configure with
#   cmake -S examples/consumer -B build/consumer -DCMAKE_PREFIX_PATH=<install prefix>
# (tests/consumer_test.sh does that against a fresh `cmake --install`).
cmake_minimum_required(VERSION 3.25)
project(centernet3d_consumer LANGUAGES CXX)

find_package(centernet3d 0.1 REQUIRED)

add_executable(detect_one detect_one.cpp)
target_link_libraries(detect_one PRIVATE centernet3d::centernet3d)

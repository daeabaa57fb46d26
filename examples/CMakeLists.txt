# Example programs. Each subfolder with a CMakeLists.txt adds its own targets.
file(GLOB fec_example_dirs LIST_DIRECTORIES true ${CMAKE_CURRENT_SOURCE_DIR}/*)
foreach(dir IN LISTS fec_example_dirs)
  if(IS_DIRECTORY ${dir} AND EXISTS ${dir}/CMakeLists.txt)
    add_subdirectory(${dir})
  endif()
endforeach()

# The quick start (README): a future-conditioned policy trained end to end.
find_package(CLI11 CONFIG REQUIRED)
add_executable(fec_quickstart quickstart.cpp)
target_link_libraries(fec_quickstart PRIVATE fec::fec CLI11::CLI11)

# Command-line clients. They call the same library functions as the service.
add_executable(flexinv flexinv_main.cpp commands.cpp compare_command.cpp diagnose_command.cpp
               estimate_command.cpp service_commands.cpp)
target_link_libraries(flexinv PRIVATE flexinv_inversion flexinv_identification flexinv_estimation
                      flexinv_service CLI11::CLI11
                      nlohmann_json::nlohmann_json flexinv_warnings)

# Example real-time client: subscribes to a trajectory and plays it with PD feedback.
add_executable(flexinv-controller controller_main.cpp)
target_link_libraries(flexinv-controller PRIVATE flexinv_service flexinv_estimation CLI11::CLI11
                      flexinv_warnings)

# The HTML report of validate/diagnose: template + uPlot (pinned npm package, fetched into the
# build tree) embedded as string constants at build time (clients/report/README.md).
set(FLEXINV_REPORT_SRC ${CMAKE_CURRENT_SOURCE_DIR}/report)
set(FLEXINV_REPORT_NPM ${CMAKE_CURRENT_BINARY_DIR}/report-npm)
set(FLEXINV_UPLOT_DIST ${FLEXINV_REPORT_NPM}/node_modules/uplot/dist)
set(FLEXINV_REPORT_GEN ${CMAKE_CURRENT_BINARY_DIR}/generated)
add_custom_command(OUTPUT ${FLEXINV_UPLOT_DIST}/uPlot.iife.min.js ${FLEXINV_UPLOT_DIST}/uPlot.min.css
  COMMAND bash ${FLEXINV_REPORT_SRC}/fetch-uplot.sh ${FLEXINV_REPORT_NPM}
  DEPENDS ${FLEXINV_REPORT_SRC}/package.json ${FLEXINV_REPORT_SRC}/package-lock.json
          ${FLEXINV_REPORT_SRC}/fetch-uplot.sh
  COMMENT "npm ci: uPlot for the HTML report" VERBATIM)
add_custom_command(OUTPUT ${FLEXINV_REPORT_GEN}/report_assets.hpp
  COMMAND ${CMAKE_COMMAND} -DTEMPLATE=${FLEXINV_REPORT_SRC}/template.html
          -DUPLOT_JS=${FLEXINV_UPLOT_DIST}/uPlot.iife.min.js
          -DUPLOT_CSS=${FLEXINV_UPLOT_DIST}/uPlot.min.css
          -DOUTPUT=${FLEXINV_REPORT_GEN}/report_assets.hpp -P ${FLEXINV_REPORT_SRC}/embed.cmake
  DEPENDS ${FLEXINV_REPORT_SRC}/template.html ${FLEXINV_REPORT_SRC}/embed.cmake
          ${FLEXINV_UPLOT_DIST}/uPlot.iife.min.js ${FLEXINV_UPLOT_DIST}/uPlot.min.css
  COMMENT "Embedding the HTML report template and uPlot" VERBATIM)
target_sources(flexinv PRIVATE ${FLEXINV_REPORT_GEN}/report_assets.hpp)
target_include_directories(flexinv PRIVATE ${FLEXINV_REPORT_GEN})

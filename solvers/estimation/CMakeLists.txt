# State estimation over any model (issue #21): the EKF and seed 000's high-gain observer
# (estimator.*, allocation-free in the loop: the controller runs it), and the offline run over a
# recording (estimate.*: noise from the data, the process noise from innovation consistency).
add_library(flexinv_estimation STATIC estimator.cpp estimate.cpp)
target_link_libraries(flexinv_estimation PUBLIC flexinv_identification flexinv_problems
                      PRIVATE flexinv_warnings)

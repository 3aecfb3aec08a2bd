# Runs bench/studies/quick.toml with the CLI, checks its results file, and makes its report.
# quick.toml promises to finish in under a minute on a 2-core CPU: this holds it to that.
file(REMOVE_RECURSE ${WORK})
file(MAKE_DIRECTORY ${WORK})
set(results ${WORK}/quick-results.json)

string(TIMESTAMP t0 "%s")
execute_process(COMMAND ${GROVE} bench --study ${SOURCE}/bench/studies/quick.toml --json ${results}
  RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
string(TIMESTAMP t1 "%s")
math(EXPR elapsed "${t1} - ${t0}")
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "grove bench --study quick.toml: exit ${rc}\n${out}\n${err}")
endif()
message(STATUS "quick study: ${elapsed} s")
if(elapsed GREATER 60)
  message(FATAL_ERROR "quick.toml took ${elapsed} s; it must stay under a minute")
endif()

execute_process(COMMAND ${CMAKE_COMMAND} -E env PYTHONPATH=${SOURCE}/bench ${PYTHON} -m grove_study.check ${results}
  RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "results check failed: exit ${rc}\n${out}\n${err}")
endif()
message(STATUS "${out}")

execute_process(COMMAND ${CMAKE_COMMAND} -E env GROVE_PYTHON=${PYTHON} MPLBACKEND=Agg
  ${GROVE} report ${results} -o ${WORK}/report
  RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
if(NOT rc EQUAL 0 OR NOT EXISTS ${WORK}/report/index.html)
  message(FATAL_ERROR "grove report: exit ${rc}\n${out}\n${err}")
endif()
file(GLOB figures ${WORK}/report/*.png)
list(LENGTH figures n)
if(n LESS 5)
  message(FATAL_ERROR "grove report wrote only ${n} figures\n${err}")
endif()
message(STATUS "report: ${n} figures in ${WORK}/report")

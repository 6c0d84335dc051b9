// Registration of the IDL's type objects once per process.
//
// fastddsgen -typeobject (service/CMakeLists.txt, DESIGN.md) puts a call of
// registerflexinvTypes() into the constructor of every generated type, nested members included:
// each call registers all of idl/flexinv.idl's types with Fast DDS's TypeObjectFactory again
// (map look-ups under its mutex), 27 us per flexinv_msgs::Reply constructed on the developers'
// VM and 80-90 us in a thread that has just slept — paid for every reply taken, moved into a
// queue and returned, every request, every progress message. The registration is idempotent and
// the factory lives as long as the process (Fast DDS deletes it in DomainParticipantFactory's
// destructor, at exit), so every call after the first one is skipped: the link wraps the
// generated function (`--wrap`, service/CMakeLists.txt) with this one, and the generated code
// stays as fastddsgen wrote it. (The first call, in whichever thread, registers as before; the
// others wait for it to finish.)
#include <mutex>

extern "C" void __real__Z20registerflexinvTypesv();  // registerflexinvTypes(), as generated

extern "C" void __wrap__Z20registerflexinvTypesv() {
  static std::once_flag once;
  std::call_once(once, [] { __real__Z20registerflexinvTypesv(); });
}

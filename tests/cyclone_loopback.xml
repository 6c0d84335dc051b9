<?xml version="1.0" encoding="UTF-8"?>
<!-- Cyclone DDS on loopback only, as flexinv's own participants (service/dds_profile.cpp): no
     multicast, unicast discovery of the well-known ports on 127.0.0.1. CYCLONEDDS_URI=file://this. -->
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain Id="any">
    <General>
      <Interfaces><NetworkInterface address="127.0.0.1"/></Interfaces>
      <AllowMulticast>false</AllowMulticast>
    </General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>30</MaxAutoParticipantIndex>
      <Peers><Peer address="127.0.0.1"/></Peers>
    </Discovery>
  </Domain>
</CycloneDDS>

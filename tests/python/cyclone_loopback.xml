<?xml version="1.0" encoding="UTF-8" ?>
<!-- Cyclone DDS on loopback only (tests and CI must not send DDS traffic anywhere else):
     the 127.0.0.1 interface, no multicast, unicast discovery of the participants on this host.
     Use with CYCLONEDDS_URI=file:///abs/path/cyclone_loopback.xml. -->
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain Id="any">
    <General>
      <Interfaces>
        <NetworkInterface address="127.0.0.1"/>
      </Interfaces>
      <AllowMulticast>false</AllowMulticast>
    </General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>40</MaxAutoParticipantIndex>
      <Peers>
        <Peer address="127.0.0.1"/>
      </Peers>
    </Discovery>
  </Domain>
</CycloneDDS>

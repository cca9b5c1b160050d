<?xml version="1.0" encoding="UTF-8"?>
<additional xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/additional_file.xsd">
    <inductionLoop id="loop_00000" lane="road_0" pos="10.0001" period="60" file="NUL"/>
    <inductionLoop id="loop_00500" lane="road_0" pos="500.0062" period="60" file="NUL"/>
    <inductionLoop id="loop_01000" lane="road_0" pos="1000.0125" period="60" file="NUL"/>
    <inductionLoop id="loop_01500" lane="road_0" pos="1500.0187" period="60" file="NUL"/>
    <inductionLoop id="loop_02000" lane="road_0" pos="2000.0250" period="60" file="NUL"/>
    <inductionLoop id="loop_02500" lane="road_0" pos="2500.0312" period="60" file="NUL"/>
    <inductionLoop id="loop_03000" lane="road_0" pos="3000.0375" period="60" file="NUL"/>
    <inductionLoop id="loop_03500" lane="road_0" pos="3500.0437" period="60" file="NUL"/>
    <inductionLoop id="loop_04000" lane="road_0" pos="4000.0500" period="60" file="NUL"/>
    <inductionLoop id="loop_04500" lane="road_0" pos="4500.0562" period="60" file="NUL"/>
    <inductionLoop id="loop_05000" lane="road_0" pos="5000.0625" period="60" file="NUL"/>
    <inductionLoop id="loop_05500" lane="road_0" pos="5500.0687" period="60" file="NUL"/>
    <inductionLoop id="loop_06000" lane="road_0" pos="6000.0750" period="60" file="NUL"/>
    <inductionLoop id="loop_06500" lane="road_0" pos="6500.0812" period="60" file="NUL"/>
    <inductionLoop id="loop_07000" lane="road_0" pos="7000.0875" period="60" file="NUL"/>
    <inductionLoop id="loop_07500" lane="road_0" pos="7500.0937" period="60" file="NUL"/>
    <inductionLoop id="loop_08000" lane="road_0" pos="8000.1000" period="60" file="NUL"/>
    <inductionLoop id="loop_08500" lane="road_0" pos="8500.1062" period="60" file="NUL"/>
    <inductionLoop id="loop_09000" lane="road_0" pos="9000.1912" period="60" file="NUL"/>
    <inductionLoop id="loop_09500" lane="road_0" pos="9500.4162" period="60" file="NUL"/>
    <inductionLoop id="loop_10000" lane="road_0" pos="9990.6366" period="60" file="NUL"/>
</additional>
